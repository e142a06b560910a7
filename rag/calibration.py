"""Calibration of the abstention thresholds on the calibration phrasings
(tests/data/retrieval_phrasings_calib.jsonl), whose styles (rag.abstention.CALIBRATION_STYLES:
polite instructions, questions) are neither the databases' alias styles nor the held-out
test styles (tests/data/README.md); the test phrasings are never read here.

Method (deterministic, no randomness):

1. Run retrieval without abstention on every calibration query and record, per query, the
   stage-1 top-1 cosine s1, the stage-1 margin m1 (top-1 minus top-2 entry), the stage-1
   margin over the best near miss mn and the stage-2 margin m2. A query is *wrong* if it
   is accepted and either id differs from the expected one; out-of-scope queries (ids
   null) are wrong whenever they are accepted.
2. The rule: accept iff s1 >= t_s and m1 >= t_m and mn >= t_n and m2 >= t_g. Candidate
   values of each threshold are the midpoints between consecutive distinct calibration
   values of its statistic above its floor, plus the floor (s1: -1, "accept all"; the
   margins: 0, so a query nearest to a near miss is never accepted), so a chosen threshold
   sits halfway between the calibration points it separates.
3. The accepted-but-wrong rate is judged by its exact one-sided 95 % upper confidence bound
   (Clopper-Pearson, common.stats.upper_bound) over the accepted calibration queries, not
   by the observed rate: 0 wrong out of 73 accepted only shows <= 4.0 %, and showing
   <= TARGET_WRONG_RATE (2 %) with no wrong answer takes 149 accepted queries.
   Certified: among the quadruples whose bound is at most the target, choose the one
   accepting the most correct in-scope queries.
   Not certifiable (no quadruple's bound reaches the target, as with the ~100 queries of the
   calibration split): choose the quadruple with the lowest bound, then the most correct
   queries; the result says `certified: false` with the bound it does reach and the accepted
   count that would be needed, and a warning is logged. With no wrong answer the lowest
   bound is the most accepted queries, so this keeps the most coverage that has no
   accepted-but-wrong calibration answer.
   Ties go to the larger thresholds (safer), compared as (t_s, t_n, t_m, t_g).

Each mode (two_stage, one_stage) is calibrated separately. `python -m rag.calibration
--write` stores the result in rag/thresholds.py with fingerprints of what it was computed
from; `load_thresholds` warns when the databases' indexed text or the split changed since.
"""
from __future__ import annotations

import argparse
import itertools
import json
import logging
import pprint
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.jsonio import dumps
from common.stats import CONFIDENCE, trials_needed, upper_bound_table
from rag.abstention import (
    CALIBRATION_SPLIT,
    CALIBRATION_STYLES,
    MODES,
    NO_ABSTENTION,
    fingerprints,
)
from rag.schema import REPO_ROOT

log = logging.getLogger(__name__)

# The held-out phrasings (rag.abstention.TEST_STYLES): benchmarks/retrieval.py only.
TEST_SPLIT = REPO_ROOT / "tests" / "data" / "retrieval_phrasings_test.jsonl"
# The second held-out set (rag.abstention.TEST2_STYLES): benchmarks/retrieval.py only.
TEST2_SPLIT = REPO_ROOT / "tests" / "data" / "retrieval_phrasings_test2.jsonl"
# The template generator's paraphrases (one generator, styles not held out): a regression table only.
LEGACY_SPLIT = REPO_ROOT / "tests" / "data" / "retrieval_paraphrases_test.jsonl"
THRESHOLDS_MODULE = Path(__file__).resolve().parent / "thresholds.py"
# The accepted-but-wrong rate the thresholds should certify (exact one-sided 95 % upper bound
# on the calibration split). A wrong answer can press an egg with pressing gains; an
# abstention only costs the task (the fallback is compliant and open), so the target is
# strict: it takes >= 149 accepted calibration queries with no wrong one, more than the
# calibration split has, so the fit reports itself uncertified (module docstring, step 3).
TARGET_WRONG_RATE = 0.02


@dataclass(frozen=True, kw_only=True)
class Paraphrase:
    text: str
    impedance_id: str | None
    gripper_id: str | None
    style: str = ""
    # "in_scope", or what an out-of-scope query is: "other_task", "near_miss", "nonsense".
    kind: str = ""


def load_paraphrases(path: Path | str, *, styles: tuple[str, ...] | None = None) -> list[Paraphrase]:
    """JSON lines {"text", "impedance_id", "gripper_id"[, "style", "kind"]}; UserError names
    file:line. With `styles`, a row of any other style is an error (a split holds only its
    own styles)."""
    path = Path(path)
    rows = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise UserError(f"{path}: cannot read ({e.strerror})") from None
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            raise UserError(f"{path}:{n}:{e.colno}: malformed JSON: {e.msg}") from None
        if not isinstance(obj, dict) or not isinstance(obj.get("text"), str):
            raise UserError(f"{path}:{n}: each line must be an object with a 'text' string")
        for key in ("impedance_id", "gripper_id"):
            if key not in obj:
                raise UserError(f"{path}:{n}: missing field {key!r}")
        style = obj.get("style", "")
        if styles is not None and style not in styles:
            raise UserError(f"{path}:{n}: style {style!r} does not belong in this split (styles: {', '.join(styles)})")
        rows.append(Paraphrase(text=obj["text"], impedance_id=obj["impedance_id"],
                               gripper_id=obj["gripper_id"], style=style, kind=obj.get("kind", "")))
    if not rows:
        raise UserError(f"{path}: no paraphrases")
    return rows


@dataclass(frozen=True, kw_only=True)
class Observation:
    """What retrieval without abstention did on one paraphrase."""

    s1: float
    m1: float
    s2: float
    m2: float
    in_scope: bool
    correct: bool  # both ids right (False for every out-of-scope query)
    impedance_correct: bool
    gripper_correct: bool
    # Stage-1 margin over the best near miss (+inf without one).
    mn: float = float("inf")


def observe(retriever, rows: list[Paraphrase], *, mode: str) -> list[Observation]:
    out = []
    for row in rows:
        r = retriever.retrieve(row.text, mode=mode, thresholds=NO_ABSTENTION)
        in_scope = row.impedance_id is not None
        imp_ok = in_scope and r.impedance_stage.top.id == row.impedance_id
        grip_ok = in_scope and r.gripper_stage.top.id == row.gripper_id
        out.append(Observation(s1=r.impedance_stage.score, m1=r.impedance_stage.margin,
                               mn=r.impedance_stage.near_miss_margin,
                               s2=r.gripper_stage.score, m2=r.gripper_stage.margin,
                               in_scope=in_scope, correct=imp_ok and grip_ok,
                               impedance_correct=imp_ok, gripper_correct=grip_ok))
    return out


def _candidates(values: np.ndarray, floor: float) -> np.ndarray:
    v = np.unique(values[np.isfinite(values)])
    mids = (v[:-1] + v[1:]) / 2.0
    return np.concatenate([[floor], mids[mids > floor]])


def calibrate(obs: list[Observation], *, target: float = TARGET_WRONG_RATE, name: str = "") -> dict:
    """The thresholds (see the module docstring) and their calibration-split statistics;
    `name` labels the warning logged when the target is not certifiable."""
    s1, m1, mn, m2 = (np.array([getattr(o, k) for o in obs]) for k in ("s1", "m1", "mn", "m2"))
    correct = np.array([o.correct for o in obs], dtype=np.float32)
    bound = upper_bound_table(len(obs))  # bound[accepted, wrong]
    t_m, t_g = _candidates(m1, 0.0), _candidates(m2, 0.0)
    # pass_m[q, i] = m1[q] >= t_m[i]; for fixed (t_s, t_n) the accepted counts of every
    # (t_m, t_g) pair are one matrix product.
    pass_m = (m1[:, None] >= t_m[None, :]).astype(np.float32)
    pass_g = (m2[:, None] >= t_g[None, :]).astype(np.float32)
    # A choice's key, compared as a tuple (larger is better): (certified, the objective, the
    # correct count); the objective is the correct count when certified, minus the bound
    # otherwise. (t_s, t_n) in descending order: the first pair reaching a key is the larger
    # one, so only a strictly better key replaces the best (the tie rule above). A pair whose
    # acceptance mask was seen before, or whose mask cannot beat the best, is skipped.
    best, seen = None, set()
    for ts, tn in itertools.product(_candidates(s1, -1.0)[::-1], _candidates(mn, 0.0)[::-1]):
        mask = (s1 >= ts) & (mn >= tn)
        key = mask.tobytes()
        if key in seen or (best is not None and not _can_beat(best[0], mask, correct, bound)):
            continue
        seen.add(key)
        w = mask.astype(np.float32)
        n_acc = np.rint((pass_m * w[:, None]).T @ pass_g).astype(int)
        n_good = np.rint((pass_m * (w * correct)[:, None]).T @ pass_g).astype(int)
        ub = bound[n_acc, n_acc - n_good]
        certified = ub <= target
        if certified.any():
            good = np.where(certified, n_good, -1)
            top = int(good.max())
            cells, cand = (1, top, top), good == top
        else:
            low = ub.min()
            top = int(n_good[ub == low].max())
            cells, cand = (0, -float(low), top), (ub == low) & (n_good == top)
        if best is not None and cells <= best[0]:
            continue
        i, j = max(map(tuple, np.argwhere(cand)))  # the larger (t_m, t_g) on ties
        best = (cells, (float(ts), float(tn), float(t_m[i]), float(t_g[j])),
                int(n_acc[i, j]), int(n_acc[i, j] - n_good[i, j]), float(ub[i, j]))
    (ok, _, n_good), (ts, tn, tm, tg), n_acc, wrong, ub = best
    n_in = sum(o.in_scope for o in obs)
    stats = {"queries": len(obs), "in_scope": n_in, "accepted": n_acc, "accepted_wrong": wrong,
             "accepted_correct": n_good, "coverage_in_scope": round(n_good / max(n_in, 1), 4),
             "target_wrong_rate": target, "confidence": CONFIDENCE,
             "accepted_wrong_upper_bound": round(ub, 4), "certified": bool(ok)}
    if not ok:
        stats["accepted_needed"] = trials_needed(target, k=wrong)
        log.warning("calibration%s: an accepted-but-wrong rate <= %.0f %% is not certifiable with these %d "
                    "queries: the best thresholds accept %d with %d wrong, exact one-sided %.0f %% upper bound "
                    "%.1f %% (%d wrong in >= %d accepted would be needed); kept the thresholds with the lowest bound",
                    f" ({name})" if name else "", 100 * target, len(obs), n_acc, wrong, 100 * CONFIDENCE,
                    100 * ub, wrong, stats["accepted_needed"])
    return {
        "impedance_min_score": float(max(ts, -1.0)),
        "impedance_min_margin": float(max(tm, 0.0)),
        "impedance_min_near_miss_margin": float(max(tn, 0.0)),
        "gripper_min_margin": float(max(tg, 0.0)),
        "calibration": stats,
    }


def _can_beat(best_key: tuple, mask: np.ndarray, correct: np.ndarray, bound: np.ndarray) -> bool:
    """Whether some choice inside `mask` could have a larger key than `best_key`: a certified
    best needs more correct queries than it has; an uncertified one a lower bound, and no
    choice in the mask has a bound below that of 0 wrong out of all the mask accepts."""
    certified, objective, _ = best_key
    if certified:
        return int((mask & correct.astype(bool)).sum()) > objective
    return bound[int(mask.sum()), 0] < -objective


def run(*, retriever, split: Path = CALIBRATION_SPLIT) -> dict:
    rows = load_paraphrases(split, styles=CALIBRATION_STYLES)
    result = {"method": ("grid over midpoints (4 thresholds), max coverage s.t. the exact one-sided 95 % upper bound "
                         "of the accepted-wrong rate <= target, else the lowest bound; see rag/calibration.py"),
              "styles": list(CALIBRATION_STYLES),
              "fingerprints": fingerprints(impedance=retriever.impedance_db, gripper=retriever.gripper_db, split=split),
              "modes": {}}
    for mode in MODES:
        result["modes"][mode] = calibrate(observe(retriever, rows, mode=mode), name=mode)
    return result


def write_module(result: dict, path: Path = THRESHOLDS_MODULE) -> None:
    text = ('"""Abstention thresholds calibrated on tests/data/retrieval_phrasings_calib.jsonl (styles\n'
            f'{", ".join(CALIBRATION_STYLES)}; the held-out test styles are never used).\n\n'
            'Generated by `python -m rag.calibration --write` (method: rag/calibration.py); do not edit.\n"""\n\n'
            f"CALIBRATION = {pprint.pformat(result, width=100, sort_dicts=True)}\n")
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Calibrate the retrieval abstention thresholds.")
    parser.add_argument("--write", action="store_true", help=f"write {THRESHOLDS_MODULE.name}")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from rag.retrieval import Retriever
    from rag.schema import load_gripper, load_impedance

    retriever = Retriever(impedance=load_impedance(), gripper=load_gripper(), thresholds=NO_ABSTENTION)
    result = run(retriever=retriever)
    print(dumps(result, indent=2))
    if args.write:
        write_module(result)
        print(f"wrote {THRESHOLDS_MODULE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
