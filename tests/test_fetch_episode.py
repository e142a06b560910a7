"""Whole episodes with the scripted expert, and the command-line entry points."""
from __future__ import annotations

import json

import pytest

from common.errors import UserError
from cli.scenarios import run_fetch
from diagrams.fetch.spec import FetchRunSpec
from scenarios.fetch.schema import list_scenarios, load_scenario, scenario_path


def test_list_scenarios_names_the_fetch_yaml_files():
    names = list_scenarios()
    assert "fetch/pick_place" in names and "fetch/quick" in names
    assert all(n.startswith("fetch/") for n in names)


def test_unknown_scenario_is_a_user_error_naming_the_file():
    with pytest.raises(UserError, match="fetch/nope"):
        scenario_path("fetch/nope")


def test_bad_scenario_field_is_a_user_error_naming_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: 3\nwheels: 4\n")
    with pytest.raises(UserError, match="bad.yaml.*wheels"):
        load_scenario(bad)
    bad.write_text("agent: telepathy\n")
    with pytest.raises(UserError, match="agent"):
        load_scenario(bad)


def test_expert_solves_the_quick_scenario_and_writes_the_run_directory(tmp_path):
    code = run_fetch(FetchRunSpec(scenario="fetch/quick", agent="expert"), str(tmp_path / "run"))
    run = tmp_path / "run"
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0, summary["history"]
    assert summary["success_strict"] and summary["success_lenient"]
    assert all(summary["stages"].values()) and not summary["dead_loop"]
    assert set(summary) >= {"success_strict", "success_lenient", "stages", "dead_loop", "steps"}
    assert 0 < summary["seconds_per_decision"] < summary["wall_time"]  # the expert's decide alone
    assert (run / "recording.html").stat().st_size > 10_000
    assert len(list((run / "frames").glob("frame_*.png"))) == 8
    steps = [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == summary["steps"] == len(list((run / "ego").glob("*.png")))
    assert [json.loads(s["reply"])["action"] for s in steps][-1] == "place"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [900000, 900002])
def test_expert_solves_full_test_episodes(seed):
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import make_episode

    sc = load_scenario(scenario_path("pick_place"), overrides={"agent": "expert"})
    s = run_episode(episode=make_episode(seed), scenario=sc)
    assert s["success_strict"], s["history"]


class _Boom(BaseException):
    """Escapes the agent's `except Exception` (a crash, not an invalid reply)."""


class _CrashingPolicy:
    def __init__(self):
        self.calls = 0

    def decide(self, obs):
        self.calls += 1
        if self.calls == 2:
            raise _Boom("simulated crash")
        return json.dumps({"reasoning": "", "action": "search_scene_frame", "action_information": 1,
                           "summarization": ""})


def test_a_run_that_fails_part_way_still_writes_summary_and_recording(tmp_path):
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import single_table_episode

    sc = load_scenario(scenario_path("quick"))
    sc.camera.width, sc.camera.height = 64, 48
    with pytest.raises(BaseException):
        run_episode(episode=single_table_episode(), scenario=sc, policy=_CrashingPolicy(), out_dir=tmp_path,
                    record=True)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["error"] and summary["steps"] == 1
    assert (tmp_path / "recording.html").stat().st_size > 10_000
