"""Several phrasings per entry (aliases, near misses) merged per entry, the
held-out-styles protocol of the phrasing sets, and precomputed queries for a closed label
set (identical results, only the embedding skipped)."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from common.errors import UserError
from rag.abstention import (
    CALIBRATION_SPLIT,
    CALIBRATION_STYLES,
    NO_ABSTENTION,
    TEST2_STYLES,
    TEST_STYLES,
    Thresholds,
)
from rag.calibration import TEST2_SPLIT, TEST_SPLIT, load_paraphrases
from rag.retrieval import TOP_K, Retriever, default_retriever
from rag.schema import (
    ALIAS_STYLES,
    GRIPPER_PATH,
    IMPEDANCE_PATH,
    _phrasings,
    load_gripper,
    load_impedance,
    parse_gripper,
    parse_impedance,
)

# Requests written by someone outside the project (part of the `free` test style).
ISSUE_QUOTES = ("glide the hand along the bumpy board while keeping contact", "pick the object up off the table",
                "lift a tabletop object with the right gripper")
# Thresholds of one vector per entry, calibrated on the template generator's paraphrases.
OLD_THRESHOLDS = Thresholds(impedance_min_score=0.4033, impedance_min_margin=0.0657, gripper_min_margin=0.0602)
KINDS = {"other_task", "near_miss", "nonsense"}


@pytest.fixture(scope="module")
def retriever() -> Retriever:
    return default_retriever()


def _norm(text: str) -> str:
    return " ".join(text.lower().split())


# ------------------------------------------------------------------ the protocol


def test_alias_calibration_and_test_styles_are_disjoint_and_each_file_holds_only_its_own():
    assert not set(ALIAS_STYLES) & set(CALIBRATION_STYLES)
    assert not set(ALIAS_STYLES) & set(TEST_STYLES)
    assert not set(CALIBRATION_STYLES) & set(TEST_STYLES)
    assert not set(TEST2_STYLES) & (set(ALIAS_STYLES) | set(CALIBRATION_STYLES) | set(TEST_STYLES))
    for path, styles in ((CALIBRATION_SPLIT, CALIBRATION_STYLES), (TEST_SPLIT, TEST_STYLES),
                         (TEST2_SPLIT, TEST2_STYLES)):
        assert {r.style for r in load_paraphrases(path, styles=styles)} == set(styles), path.name


def test_phrasing_sets_are_large_enough_valid_and_disjoint_from_each_other_and_the_databases():
    imp, grip = load_impedance(), load_gripper()
    database = {_norm(t) for db in (imp, grip) for e in db.entries for _, t in _phrasings(e)}
    calib, test, test2 = (load_paraphrases(p) for p in (CALIBRATION_SPLIT, TEST_SPLIT, TEST2_SPLIT))
    for rows in (calib, test, test2):
        per_style = Counter(r.style for r in rows if r.impedance_id is not None)
        assert min(per_style.values()) >= 25, per_style
        for style in per_style:
            in_style = [r for r in rows if r.style == style]
            assert {r.impedance_id for r in in_style} - {None} == set(imp.ids()), style
            assert {r.kind for r in in_style if r.impedance_id is None} == KINDS, style
        for r in rows:
            assert (r.impedance_id is None) == (r.gripper_id is None) == (r.kind != "in_scope")
            assert r.impedance_id is None or (r.impedance_id in imp.ids() and r.gripper_id in grip.ids())
            assert _norm(r.text) not in database, r.text
    texts = [{_norm(r.text) for r in rows} for rows in (calib, test, test2)]
    assert not texts[0] & texts[1] and not texts[0] & texts[2] and not texts[1] & texts[2]
    assert set(ISSUE_QUOTES) <= {r.text for r in test if r.style == "free"}


def test_a_split_refuses_rows_of_another_style_naming_file_and_line(tmp_path):
    p = tmp_path / "c.jsonl"
    rows = [{"text": "could you wipe the table", "style": "instruction", "impedance_id": "wipe_table",
             "gripper_id": "sponge"}, {"text": "wipe table", "style": "terse", "impedance_id": "wipe_table",
                                       "gripper_id": "sponge"}]
    p.write_text("\n".join(json.dumps(r) for r in rows))
    with pytest.raises(UserError, match=rf"^{p}:2: style 'terse' does not belong in this split"):
        load_paraphrases(p, styles=CALIBRATION_STYLES)


# ------------------------------------------------------------------ several vectors per entry


class TableEmbedder:
    """Fixed unit vectors for known texts: merging can be checked exactly."""

    def __init__(self, table: dict[str, list[float]]):
        self.table = {k: np.asarray(v, np.float32) / np.linalg.norm(v) for k, v in table.items()}
        self.dim = 3

    def encode(self, texts, batch_size=64):
        return np.stack([self.table[t] for t in texts])

    def encode_one(self, text):
        return self.encode([text])


def _entry(i: str, **extra) -> dict:
    return {"id": i, "label": f"l{i}", "description": f"d{i}", "arms": {"right": {"K": [1.0] * 3, "D": [1.0] * 3}},
            "provenance": "test", **extra}


def test_two_aliases_of_one_entry_are_merged_so_the_margin_is_between_entries():
    imp = parse_impedance({"schema": "impedance/1", "entries": [
        _entry("a", aliases={"terse": ["a one", "a two"]}), _entry("b")]}, path=Path("imp.json"))
    grip = parse_gripper({"schema": "gripper/1", "entries": [
        {"id": g, "label": g, "description": "d", "material": {"right": "rigid"}, "angle": {"right": 0.1},
         "provenance": "test"} for g in ("ga", "gb")]}, path=Path("grip.json"))
    r = Retriever(impedance=imp, gripper=grip, thresholds=NO_ABSTENTION, embedder=TableEmbedder({
        "la. da": [0.2, 1, 0], "a one": [1, 0.05, 0], "a two": [1, 0, 0.05], "lb. db": [0.8, 0.6, 0],
        "la": [0, 1, 0], "q": [1, 0.02, 0.02], "ga. d Material: rigid.": [1, 0, 0],
        "gb. d Material: rigid.": [0, 1, 0]}))
    raw_scores, raw_rows = r._stages["impedance"].index.search(r.embedder.encode_one("q"), 2)
    assert list(raw_rows[0]) in ([1, 2], [2, 1])  # FAISS alone: two phrasings of "a", ~0 apart
    assert raw_scores[0, 0] - raw_scores[0, 1] < 1e-3
    result = r.retrieve("q", mode="one_stage")
    s1 = result.impedance_stage
    assert [h.id for h in s1.hits] == ["a", "b"] and s1.top.via in ("a one", "a two")
    q, b = r.embedder.table["q"], r.embedder.table["lb. db"]
    assert s1.margin == pytest.approx(s1.score - float(q @ b), abs=1e-6) and s1.margin > 0.15


def test_every_shipped_alias_finds_its_own_entry_with_a_positive_margin_over_another_entry(retriever):
    aliases = [(e.id, a) for e in retriever.impedance_db.entries for a in e.index_texts[1:]]
    results = retriever.retrieve_many([a for _, a in aliases], thresholds=NO_ABSTENTION)
    stage = retriever._stages["impedance"]
    merged_ties = 0
    for (entry_id, alias), result in zip(aliases, results):
        s1 = result.impedance_stage
        ids = [h.id for h in s1.hits]
        assert ids[0] == entry_id and len(set(ids)) == len(ids) == TOP_K, (alias, ids)
        assert s1.margin == pytest.approx(s1.hits[0].score - s1.hits[1].score) and s1.margin > 0.0, alias
        _, rows = stage.index.search(retriever.embedder.encode_one(alias), 2)
        merged_ties += stage._owner[rows[0, 0]] == stage._owner[rows[0, 1]]
    assert merged_ties > len(aliases) // 4  # without the merge these would be near-zero margins


def test_a_near_miss_is_a_rival_never_an_entry_and_abstains(retriever):
    r = retriever.retrieve("slice the tomato")
    s1 = r.impedance_stage
    assert s1.near_miss is not None and s1.near_miss.via == "slice the tomato" and s1.near_miss.id == "pick_tomato"
    assert s1.near_miss_margin < 0.0 and all(h.via != "slice the tomato" for h in s1.hits)
    assert r.abstained and "near miss 'slice the tomato'" in r.reason
    assert not retriever.retrieve("slice the tomato", thresholds=NO_ABSTENTION).abstained


def test_a_held_out_request_the_old_single_vector_index_missed_now_resolves(retriever):
    def strip(path):
        raw = json.loads(Path(path).read_text())
        for e in raw["entries"]:
            e.pop("aliases", None), e.pop("near_misses", None)
        return raw

    old = Retriever(impedance=parse_impedance(strip(IMPEDANCE_PATH), path=IMPEDANCE_PATH),
                    gripper=parse_gripper(strip(GRIPPER_PATH), path=GRIPPER_PATH),
                    embedder=retriever.embedder, thresholds=OLD_THRESHOLDS)
    text = "lift a tabletop object with the right gripper"  # style `free`
    before = old.retrieve(text)
    assert before.abstained and "impedance margin" in before.reason
    after = retriever.retrieve(text)
    assert not after.abstained and (after.impedance.id, after.gripper.id) == ("grasp_lift", "wooden_block")


def test_held_out_styles_regression_floor(retriever):
    """benchmarks/retrieval.py prints the per-style table; these are floors below it."""
    rows = load_paraphrases(TEST_SPLIT, styles=TEST_STYLES)
    results = retriever.retrieve_many([r.text for r in rows])
    ins = [(r, x) for r, x in zip(rows, results) if r.impedance_id is not None]
    oos = [x for r, x in zip(rows, results) if r.impedance_id is None]
    top1 = np.mean([(x.impedance_stage.top.id, x.gripper_stage.top.id) == (r.impedance_id, r.gripper_id)
                    for r, x in ins])
    accepted = [(r, x) for r, x in zip(rows, results) if not x.abstained]
    wrong = sum(r.impedance_id is None or (x.impedance.id, x.gripper.id) != (r.impedance_id, r.gripper_id)
                for r, x in accepted)
    assert top1 >= 0.88
    assert np.mean([x.abstained for _, x in ins]) <= 0.25
    assert wrong / len(accepted) <= 0.05
    assert np.mean([x.abstained for x in oos]) >= 0.94


# ------------------------------------------------------------------ precomputed queries


def _same(a, b) -> None:
    for sa, sb in ((a.impedance_stage, b.impedance_stage), (a.gripper_stage, b.gripper_stage)):
        assert sa.query == sb.query and sa.hits == sb.hits and sa.near_miss == sb.near_miss  # exact floats
    assert (a.abstained, a.reason, a.impedance, a.gripper) == (b.abstained, b.reason, b.impedance, b.gripper)


def test_precomputed_labels_give_exactly_the_ids_and_scores_of_live_embedding(retriever):
    live = Retriever(impedance=retriever.impedance_db, gripper=retriever.gripper_db, embedder=retriever.embedder)
    warm = Retriever(impedance=retriever.impedance_db, gripper=retriever.gripper_db, embedder=retriever.embedder)
    labels = [e.label for e in retriever.impedance_db.entries] + ["grab that block and hold it up"]
    assert warm.warm(labels) == 2 * len(labels) and warm.warm(labels) == 0
    assert warm.precomputed_queries >= set(labels)
    for label in labels:
        for mode, n in (("two_stage", 2), ("one_stage", 1)):
            a, b = live.retrieve(label, mode=mode), warm.retrieve(label, mode=mode)
            _same(a, b)
            assert (a.precomputed, b.precomputed) == (0, n)
    other = "put the sponge to the table and wipe"  # not warmed: embedded live
    assert warm.retrieve(other).precomputed == 0
    _same(live.retrieve(other), warm.retrieve(other))


def test_warming_refuses_an_unusable_label_in_one_line(retriever):
    with pytest.raises(UserError, match="empty query"):
        retriever.warm(["   "])


def test_the_threshold_ceiling_scores_with_the_retrievers_rule_what_the_calibrator_counted(retriever):
    """benchmarks/retrieval.py scores a fold by retrieving with its thresholds (Thresholds.reasons);
    in-sample that must give the accepted and wrong counts the calibrator's own vectorised rule
    counted when it chose them."""
    from benchmarks.retrieval import threshold_ceiling

    rows = load_paraphrases(CALIBRATION_SPLIT, styles=CALIBRATION_STYLES)
    (fold,) = threshold_ceiling(retriever, {"calibration": rows}, folds=((("calibration",), ("calibration",)),))
    got, counted = fold["scored"]["all"], fold["calibration"]
    assert (got["accepted"], got["accepted_wrong"]) == (counted["accepted"], counted["accepted_wrong"])
    assert got["answered_correctly"] == pytest.approx(counted["accepted_correct"] / counted["in_scope"])
