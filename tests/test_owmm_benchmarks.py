"""benchmarks/owmm_steps.py (scoring functions, end to end on a synthetic dataset with a fake
policy) and benchmarks/owmm_episodes.py's table."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import owmm_episodes, owmm_steps
from benchmarks.owmm_steps import affordance, decision_correct, iou
from vlm.fetch.dataset import DatasetWriter, agent_image
from vlm.fetch.owmm_schema import ParsedAction, parse_reply


# -- scoring ------------------------------------------------------------------------------------
def test_iou():
    assert iou([100, 100, 300, 300], [100, 100, 300, 300]) == 1.0
    assert iou([0, 0, 100, 100], [200, 200, 300, 300]) == 0.0
    assert iou([0, 0, 100, 100], [100, 0, 200, 100]) == 0.0  # touching
    assert iou([100, 100, 300, 300], [250, 100, 450, 300]) == pytest.approx(1 / 7)
    assert iou(None, [0, 0, 1, 1]) == 0.0


def test_affordance():
    box = [100, 100, 300, 300]
    assert affordance("pick", box, "pick", box) == 1.0
    assert affordance("place", box, "pick", box) == 0.0  # wrong action
    assert affordance("pick", None, "pick", box) == 0.0
    assert affordance("pick", [0, 0, 0, 0], "pick", [1000, 1000, 1000, 1000]) == pytest.approx(0.0)
    assert affordance("nav_to_point", [250, 100, 450, 300], "nav_to_point", box) == \
        pytest.approx(1 - 150 / (1000 * math.sqrt(2)))


def test_decision_correct():
    gold_box = {"action": "pick", "frame": 0, "box": [100, 100, 300, 300]}
    gold_frame = {"action": "search_scene_frame", "frame": 3, "box": None}
    assert decision_correct(ParsedAction(action="pick", box=(100, 100, 300, 300)), gold_box)
    assert decision_correct(ParsedAction(action="pick", box=(110, 100, 300, 300)), gold_box)  # IoU 0.95
    assert not decision_correct(ParsedAction(action="pick", box=(250, 100, 450, 300)), gold_box)  # IoU 1/7
    assert not decision_correct(ParsedAction(action="place", box=(100, 100, 300, 300)), gold_box)
    assert not decision_correct(parse_reply("garbage"), gold_box)
    assert decision_correct(ParsedAction(action="search_scene_frame", frame=3), gold_frame)
    assert not decision_correct(ParsedAction(action="search_scene_frame", frame=4), gold_frame)


# -- owmm_steps end to end ----------------------------------------------------------------------
GOLD = {"search_scene_frame": ParsedAction(action="search_scene_frame", frame=3),
        "nav_to_point": ParsedAction(action="nav_to_point", box=(100, 100, 300, 300)),
        "pick": ParsedAction(action="pick", box=(400, 400, 600, 700)),
        "place": ParsedAction(action="place", box=(200, 500, 500, 900))}
# Episode 1 (instruction "B") gets these replies instead of the gold one.
WRONG = {"search_scene_frame": ParsedAction(action="search_scene_frame", frame=5).to_json(),
         "nav_to_point": ParsedAction(action="nav_to_point", box=(250, 100, 450, 300)).to_json(),  # IoU 1/7
         "pick": "garbage, not JSON"}


def _sample(step, instruction, action):
    g = GOLD.get(action)
    return {"step": step, "instruction": instruction, "outcomes": [f"Step {k}: x -> ok" for k in range(1, step)],
            "summaries": [f"s{k}" for k in range(1, step)], "history": "", "reply": g.to_json() if g else "",
            "action": action, "frame": g.frame if g and g.frame else 0, "box": list(g.box) if g and g.box else None,
            "box_image": 0 if g and g.box else -1}


def _dataset(path):
    rng = np.random.default_rng(0)
    w = DatasetWriter(path, split="val")
    for e, instruction in enumerate(("A", "B")):
        frames = [rng.integers(0, 255, (120, 160, 3), dtype=np.uint8) for _ in range(8)]
        actions = [*GOLD, ""] if e == 1 else list(GOLD)  # a sample without a valid gold action: skipped
        decisions = [(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), np.ones((120, 160), np.float32),
                      rng.permutation(8), _sample(k + 1, instruction, a)) for k, a in enumerate(actions)]
        w.add_episode(seed=800000 + e, instruction=instruction, frames=frames, decisions=decisions)
    w.close()


class FakePolicy:
    name = "fake"

    def __init__(self):
        self.seen = []

    def decide(self, obs):
        assert obs.rgb.shape == (480, 640, 3) and obs.depth.shape == (480, 640)
        assert len(obs.frames) == 8 and all(f.rgb.shape == (480, 640, 3) for f in obs.frames)
        assert [f.index for f in obs.frames] == list(range(1, 9))
        assert len(obs.outcomes) == len(obs.summaries) == obs.step - 1
        self.seen.append(obs)
        action = list(GOLD)[obs.step - 1]
        if obs.instruction == "B" and action in WRONG:
            return WRONG[action]
        return GOLD[action].to_json()


def test_owmm_steps_end_to_end(tmp_path, capsys):
    from vlm.fetch.dataset import iter_shards

    data = tmp_path / "val"
    _dataset(data)
    policy = FakePolicy()
    out = tmp_path / "steps.json"
    assert owmm_steps.main(["--data", str(data), "--out", str(out)], policy=policy) == 0
    # the agent's downscale of what it got is the stored image (run-time pixels)
    shard = next(iter_shards(data))
    assert np.array_equal(agent_image(policy.seen[0].rgb), shard.ego[0])
    assert np.array_equal(agent_image(policy.seen[0].frames[0].rgb), shard.images(0)[0])

    report = json.loads(out.read_text())
    m = report["metrics"]
    assert report["skipped_invalid_gold"] == 1 and len(report["samples"]) == 8
    aff_nav = 1 - 150 / (1000 * math.sqrt(2))
    expect = {
        "search_scene_frame": dict(n=2, decision_accuracy=0.5, action_accuracy=1.0, frame_accuracy=0.5,
                                   affordance=None, iou=None, parse_failure_rate=0.0),
        "nav_to_point": dict(n=2, decision_accuracy=0.5, action_accuracy=1.0, frame_accuracy=None,
                             affordance=(1 + aff_nav) / 2, iou=(1 + 1 / 7) / 2, iou50=0.5, parse_failure_rate=0.0),
        "pick": dict(n=2, decision_accuracy=0.5, action_accuracy=0.5, affordance=0.5, iou=1.0, iou50=1.0,
                     parse_failure_rate=0.5),
        "place": dict(n=2, decision_accuracy=1.0, action_accuracy=1.0, affordance=1.0, iou=1.0, parse_failure_rate=0.0),
        "all": dict(n=8, decision_accuracy=5 / 8, action_accuracy=7 / 8, frame_accuracy=0.5, n_box=6,
                    affordance=(1 + aff_nav + 1 + 0 + 1 + 1) / 6, iou=(1 + 1 / 7 + 1 + 1 + 1) / 5,
                    parse_failure_rate=1 / 8),
    }
    for group, values in expect.items():
        for key, value in values.items():
            got = m[group][key]
            assert (got is None) if value is None else got == pytest.approx(value), (group, key, got, value)
    assert m["all"]["ms_median"] >= 0
    text = capsys.readouterr().out
    from common.stats import rate

    assert f"| all | 8 | {rate(5, 8)} | {rate(7, 8)} | {rate(1, 2)} |" in text and "OWMM-VLM-38B" in text


def test_owmm_steps_limit(tmp_path):
    data = tmp_path / "val"
    _dataset(data)
    out = tmp_path / "steps.json"
    owmm_steps.main(["--data", str(data), "--limit", "3", "--out", str(out)], policy=FakePolicy())
    assert json.loads(out.read_text())["metrics"]["all"]["n"] == 3


# -- owmm_episodes' table -----------------------------------------------------------------------
def test_owmm_episodes_table():
    rows = [{"success_strict": True, "success_lenient": True, "stages": {"at_object": True}, "dead_loop": False,
             "steps": 6, "decisions": 6, "sim_time": 60.0, "timing": {"wall_time": 30.0, "cpu_time": 30.0}},
            {"success_strict": False, "success_lenient": False, "stages": {}, "dead_loop": True,
             "steps": 4, "decisions": 4, "sim_time": 40.0, "timing": {"wall_time": 20.0, "cpu_time": 20.0}}]
    assert owmm_episodes.seconds_per_decision(rows) == (pytest.approx(5.0), "episode wall time / decisions")
    md = owmm_episodes.table(rows, "embedded")
    from common.stats import rate

    assert f"| success (strict) | {rate(1, 2)} |" in md and "| dead loops | 1 |" in md
    assert "| seconds per decision (episode wall time / decisions) | 5.00 s |" in md
    assert "strict 21.9 %, lenient 51.5 %, 0 dead loops" in md
    for r, spd in zip(rows, (0.2, 0.4)):
        r["timing"]["seconds_per_decision"] = spd
    assert owmm_episodes.seconds_per_decision(rows) == (pytest.approx(0.28), "the agent's decide")


def test_owmm_episodes_malformed_agent_is_one_line_naming_the_option(capsys, tmp_path):
    assert owmm_episodes.main(["--agent", "bogus:", "--episodes", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --agent: agent: unknown agent 'bogus:'") and "\n" not in err
    assert not (tmp_path / "report.json").exists()


def _shard_of(tmp_path):
    from vlm.fetch.dataset import iter_shards

    data = tmp_path / "val"
    _dataset(data)
    return next(iter_shards(data))


def test_owmm_steps_blank_and_swapped_frames_replace_only_the_scene_frames(tmp_path):
    shard = _shard_of(tmp_path)
    i = 0  # a sample of episode 0
    blank = owmm_steps.sample_observation(shard, i, "blank_frames")
    assert all(np.all(f.rgb == owmm_steps.GREY) for f in blank.frames)
    assert np.array_equal(agent_image(blank.rgb), shard.ego[i])
    swapped = owmm_steps.sample_observation(shard, i, "swap_frames")
    other = shard.frames[1][shard.perm[i].astype(int)]  # the next episode's frames, same order
    assert all(np.array_equal(agent_image(f.rgb), other[k]) for k, f in enumerate(swapped.frames))
    ego = owmm_steps.sample_observation(shard, i, "blank_ego")
    assert np.all(ego.rgb == owmm_steps.GREY) and np.all(np.isinf(ego.depth))
    assert np.array_equal(agent_image(ego.frames[0].rgb), shard.images(i)[0])


def test_owmm_steps_paraphrase_uses_unseen_phrasing_with_the_same_names(tmp_path):
    from scenarios.fetch.homes import INSTRUCTION_TEMPLATES

    shard = _shard_of(tmp_path)
    original = INSTRUCTION_TEMPLATES[0].format(object="red mug", receptacle="sofa", goal="kitchen table")
    shard.samples[0]["instruction"] = original
    obs = owmm_steps.sample_observation(shard, 0, "paraphrase")
    assert obs.instruction != original and obs.instruction in {
        t.format(object="red mug", receptacle="sofa", goal="kitchen table") for t in owmm_steps.UNSEEN_TEMPLATES}
    assert not set(owmm_steps.UNSEEN_TEMPLATES) & set(INSTRUCTION_TEMPLATES)
    with pytest.raises(ValueError, match="not in a generator phrasing"):
        owmm_steps.sample_observation(shard, 1, "paraphrase")  # instruction "A"


def test_owmm_steps_records_the_perturbation(tmp_path):
    data = tmp_path / "val"
    _dataset(data)
    out = tmp_path / "steps.json"
    owmm_steps.main(["--data", str(data), "--perturb", "blank_ego", "--out", str(out)], policy=FakePolicy())
    assert json.loads(out.read_text())["perturb"] == "blank_ego"


def test_owmm_steps_sorts_the_wrong_decisions_by_kind(tmp_path, capsys):
    data = tmp_path / "val"
    _dataset(data)
    out = tmp_path / "steps.json"
    owmm_steps.main(["--data", str(data), "--out", str(out)], policy=FakePolicy())
    wrong = json.loads(out.read_text())["wrong_decisions"]
    # episode "B": a wrong frame, a nav box with IoU 1/7, an unparsable pick reply
    assert wrong == {"n": 3, "parse_failures": 1, "wrong_action": {}, "wrong_action_first_step": 0,
                     "wrong_frame": 1, "box_below_threshold": 1}
    assert "wrong decisions: 3 (unparsed 1; wrong action: none" in capsys.readouterr().out
    records = [{"correct": False, "parse_error": None, "action_ok": False, "gold_action": "nav_to_point",
                "action": "search_scene_frame", "step": 1}]
    assert owmm_steps.wrong_decisions(records)["wrong_action"] == {"nav_to_point -> search_scene_frame": 1}
    assert owmm_steps.wrong_decisions(records)["wrong_action_first_step"] == 1


def test_episode_reports_are_compared_paired_on_their_common_seeds():
    from benchmarks.fetch_expert import paired_lines

    after = [{"seed": s, "success_strict": s != 3, "success_lenient": True} for s in range(10)]
    before = [{"seed": s, "success_strict": s not in (3, 4, 5), "success_lenient": s != 9} for s in range(12)]
    head, strict, lenient = paired_lines(after, before)
    assert "10 common seeds" in head
    assert "2 only here, 0 only there, p = 0.5" in strict
    assert "1 only here, 0 only there, p = 1" in lenient
