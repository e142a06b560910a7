"""The embedded OWMM agent (vlm/fetch/embedded_agent.py, vlm/fetch/train_agent.py): `train-agent`
trains on a tiny synthetic decision dataset and writes weights + a model card; the loaded agent
answers an Observation with JSON the strict parser accepts, deterministically, with a valid box;
the box reference follows the history; bad weights files end in one line naming the file;
training is reproducible."""
from __future__ import annotations

import json

import numpy as np
import pytest

import app
from common.errors import UserError
from vlm.fetch.dataset import IMAGE_SIZE, DatasetWriter
from vlm.fetch.embedded_agent import (
    EmbeddedAgent,
    canonical_history,
    compose_reply,
    holding,
    parse_instruction,
    reference_image,
)
from vlm.fetch.observation import FrameView, make_observation
from vlm.fetch.owmm_schema import parse_reply

W, H = IMAGE_SIZE
INSTRUCTION = "Move the red mug from the counter to the sofa."
NAMES = {"object": "red mug", "receptacle": "counter", "goal": "sofa"}
RETRIEVED = "retrieved scene frame {k}; the next nav_to_point box refers to Image-{k}"


def _episode(rng, seed: int):
    """Eight frames and six decisions (search, nav on the frame, pick, search, nav, place)
    with the fields the dataset generator writes."""
    frames = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(8)]
    k1, k2 = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    steps = [("search_scene_frame", k1, None, -1), ("nav_to_point", 0, [300, 200, 500, 400], k1),
             ("pick", 0, [400, 500, 520, 640], 0), ("search_scene_frame", k2, None, -1),
             ("nav_to_point", 0, [100, 300, 260, 450], k2), ("place", 0, [600, 550, 700, 680], 0)]
    outcomes, summaries, decisions = [], [], []
    results = [RETRIEVED.format(k=k1), "navigation succeeded: base at (1.00, 2.00) facing the point",
               "pick succeeded: holding the object", RETRIEVED.format(k=k2),
               "navigation succeeded: base at (3.00, 1.00) facing the point",
               "place succeeded: the object was released"]
    for i, (action, frame, box, box_image) in enumerate(steps):
        held = holding(outcomes)
        info = frame if action == "search_scene_frame" else box
        reply = compose_reply(action, info, names=NAMES, held=held, ref=max(box_image, 0))
        obs = make_observation(step=i + 1, instruction=INSTRUCTION, frames=[], rgb=np.zeros((2, 2, 3), np.uint8),
                               depth=np.zeros((2, 2), np.float32), outcomes=outcomes, summaries=summaries)
        meta = {"step": i + 1, "instruction": INSTRUCTION, "outcomes": list(outcomes), "summaries": list(summaries),
                "history": obs.history_text(), "reply": reply, "action": action, "frame": frame, "box": box,
                "box_image": box_image}
        ego = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        decisions.append((ego, np.ones((H, W), np.float32), rng.permutation(8), meta))
        what = (f"search_scene_frame({frame})" if action == "search_scene_frame"
                else f"{action}([{', '.join(map(str, box))}])")
        outcomes.append(f"Step {i + 1}: {what} -> {results[i]}")
        summaries.append(json.loads(reply)["summarization"])
    return frames, decisions


def _dataset(path, split: str, seeds):
    rng = np.random.default_rng(seeds[0])
    w = DatasetWriter(path, split=split, episodes_per_shard=2)
    for s in seeds:
        frames, decisions = _episode(rng, s)
        w.add_episode(seed=s, instruction=INSTRUCTION, frames=frames, decisions=decisions)
    w.close(generator={"name": "test"})
    return path


def _train(tmp_path, name: str, seed: int = 0):
    data = tmp_path / "train"
    if not data.exists():
        _dataset(data, "train", [1, 2, 3])
        _dataset(tmp_path / "val", "val", [100])
    out, card = tmp_path / f"{name}.safetensors", tmp_path / f"{name}.md"
    assert app.main(["train-agent", "--data", str(data), "--val", str(tmp_path / "val"), "--epochs", "1",
                     "--batch", "8", "--seed", str(seed), "--threads", "1", "--out", str(out),
                     "--card", str(card)]) == 0
    return out, card


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("owmm"), "agent")


def _observation(rng, outcomes=(), summaries=()):
    frames = [FrameView(index=k, rgb=rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)) for k in range(1, 9)]
    return make_observation(step=len(outcomes) + 1, instruction=INSTRUCTION, frames=frames,
                            rgb=rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
                            depth=np.ones((480, 640), np.float32), outcomes=outcomes, summaries=summaries)


def test_train_agent_writes_weights_and_a_model_card(trained):
    out, card = trained
    assert out.is_file() and out.stat().st_size < 50e6
    text = card.read_text()
    assert "Held-out numbers" in text and "action accuracy" in text and "What it does not do" in text
    assert "Reproduce" in text and "python app.py train-agent --data " in text and "--epochs 1 --batch 8" in text


def test_decide_returns_a_reply_the_parser_accepts_twice_the_same(trained):
    agent = EmbeddedAgent.load(trained[0], threads=1)
    assert agent.name == "embedded"
    rng = np.random.default_rng(7)
    for outcomes in ((), (f"Step 1: search_scene_frame(3) -> {RETRIEVED.format(k=3)}",),
                     ("Step 1: pick([1, 2, 3, 4]) -> pick succeeded: holding the object",)):
        obs = _observation(rng, outcomes, ("I am looking.",) * len(outcomes))
        a, b = agent.decide(obs), agent.decide(obs)
        assert a == b
        parsed = parse_reply(a)
        assert parsed.ok, parsed
        assert set(json.loads(a)) == {"reasoning", "action", "action_information", "summarization"}
        if parsed.box is not None:
            x1, y1, x2, y2 = parsed.box
            assert all(float(v).is_integer() for v in parsed.box)
            assert 0 <= x1 < x2 <= 1000 and 0 <= y1 < y2 <= 1000
        else:
            assert 1 <= parsed.frame <= 8


def test_every_action_writes_a_valid_reply_with_the_expert_s_sentences():
    for action, info in (("search_scene_frame", 4), ("nav_to_point", (0, 0, 1, 1)), ("pick", (10, 20, 30, 40)),
                         ("place", (999, 999, 1000, 1000))):
        for held in (False, True):
            reply = compose_reply(action, info, names=NAMES, held=held, ref=2 if action == "nav_to_point" else 0)
            assert parse_reply(reply).ok
            assert "red mug" in json.loads(reply)["summarization"]


def test_after_retrieving_frame_3_the_nav_box_refers_to_image_3():
    retrieved = f"Step 1: search_scene_frame(3) -> {RETRIEVED.format(k=3)}"
    assert reference_image([]) == 0
    assert reference_image([retrieved]) == 3
    # The history line (last summary + last outcome) says the same.
    assert reference_image("I am looking for the counter. " + retrieved) == 3
    # A pick / an invalid reply in between keep the reference (the dispatcher's rule) ...
    assert reference_image([retrieved, "Step 2: invalid reply -> invalid reply (not_json): empty reply"]) == 3
    # ... a nav_to_point ends it, whatever its result.
    nav_failed = "Step 2: nav_to_point([1, 2, 3, 4]) -> navigation failed: no reachable free spot near the point"
    assert reference_image([retrieved, nav_failed]) == 0
    assert reference_image(["Step 1: search_scene_frame(9) -> failed: there is no scene frame 9"]) == 0


def test_instruction_phrasings_name_object_and_receptacles():
    assert parse_instruction(INSTRUCTION) == NAMES
    assert parse_instruction("Could you bring the red mug on the counter over to the sofa?") == NAMES
    assert parse_instruction("Grab the red mug off the counter and set it down on the sofa.") == NAMES
    assert parse_instruction("Dance.")["object"] == "object"


def test_history_text_is_embedded_without_box_coordinates_or_metric_numbers():
    line = ("I am on my way. Step 2: nav_to_point([300, 200, 500, 400]) -> navigation succeeded: base at "
            "(1.00, -2.50) facing the point")
    assert canonical_history(line) == ("I am on my way. Step 2: nav_to_point(box) -> navigation succeeded: "
                                       "base at (x, x) facing the point")
    assert canonical_history(RETRIEVED.format(k=3)) == RETRIEVED.format(k=3)


def test_missing_or_corrupt_weights_end_in_one_line_naming_the_file(tmp_path, trained):
    missing = tmp_path / "none.safetensors"
    with pytest.raises(UserError, match="none.safetensors.*train-agent") as e:
        EmbeddedAgent.load(missing)
    assert "\n" not in str(e.value)
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"\x00not a safetensors file")
    with pytest.raises(UserError, match="corrupt.safetensors") as e:
        EmbeddedAgent.load(corrupt)
    assert "\n" not in str(e.value)
    from safetensors.torch import load_file, safe_open, save_file

    tensors = load_file(str(trained[0]))
    with safe_open(str(trained[0]), framework="pt") as f:
        metadata = f.metadata()
    arch = json.loads(metadata["arch"])
    arch["widths"] = [8, 8, 8]
    mismatch = tmp_path / "mismatch.safetensors"
    save_file(tensors, str(mismatch), metadata=dict(metadata, arch=json.dumps(arch)))
    with pytest.raises(UserError, match="mismatch.safetensors: config mismatch"):
        EmbeddedAgent.load(mismatch)


def test_training_twice_with_the_same_seed_gives_identical_weights(tmp_path):
    from safetensors.torch import load_file

    a = load_file(str(_train(tmp_path, "a", seed=5)[0]))
    b = load_file(str(_train(tmp_path, "b", seed=5)[0]))
    assert a.keys() == b.keys()
    assert all(bool((a[k] == b[k]).all()) for k in a)


def test_name_dropout_gives_training_decisions_the_generic_names_of_an_unparsed_instruction(tmp_path, monkeypatch):
    import torch

    from vlm.fetch import train_agent
    from vlm.fetch.embedded_agent import ARCH

    data = train_agent.load_data([_dataset(tmp_path / "d", "train", [7])])
    train_agent.embed_strings([data])
    lab = train_agent.labels(data)
    rows = np.arange(len(data["samples"]))
    dim = ARCH["text_dim"]
    texts = {t for r in data["samples"] for t in train_agent.text_fields(r["instruction"], r["history"], r["outcomes"])}
    table = {s: i for i, s in enumerate(sorted({*texts, "object", "receptacle", "goal"}))}
    kept = train_agent.collate(data, lab, rows)["text"].reshape(len(rows), -1, dim)  # no generator: no dropout
    assert torch.allclose(kept[:, 2], torch.from_numpy(data["text_table"][table["red mug"]]))
    monkeypatch.setattr(train_agent, "NAME_DROPOUT", 1.0)
    dropped = train_agent.collate(data, lab, rows, torch.Generator().manual_seed(0))["text"].reshape(len(rows), -1, dim)
    assert torch.allclose(dropped[:, 2], torch.from_numpy(data["text_table"][table["object"]]))
    for r, s in zip(dropped, data["samples"]):
        target = "goal" if holding(s["outcomes"]) else "receptacle"
        assert torch.allclose(r[3], torch.from_numpy(data["text_table"][table[target]]))
    assert torch.allclose(dropped[:, :2], kept[:, :2])  # the instruction and history stay
