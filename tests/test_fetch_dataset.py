"""The kinematic Fetch expert and its training data (diagrams/fetch/kinematic_episode.py,
diagrams/fetch/dataset.py, vlm/fetch/frame_order.py): a train episode is completed with a
plausible action sequence, outcome and history lines are the dispatcher's, the render world
renders what the station renders, the nav goal is where the planner's path ends, frames are
shuffled per sample with every frame id renamed consistently, the same seeds give the same
samples, the CLI fails in one line, and export-owmm writes nine-image InternVL samples."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
from fetch_system_fixtures import advance, out
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F

from app import main
from diagrams.fetch.dataset import export_owmm, generate
from diagrams.fetch.kinematic_episode import (
    KinematicRenderer,
    run_kinematic_episode,
    shared_kinematics,
)
from scenarios.fetch.homes import OccupancyGrid, choose_place_spot, make_episode
from scenarios.fetch.schema import load_scenario, scenario_path
from skills.fetch.kinematic import start_positions
from skills.fetch.navigation import GridPlanner, NavParams
from skills.fetch.pose_graph import render_pose_graph, sample_frame_specs
from skills.fetch.types import AgentAction, ArmState, NavState
from systems.fetch.dispatcher import ActionDispatcher
from vlm.fetch.dataset import iter_shards
from vlm.fetch.frame_order import (
    rename_reply,
    rename_text,
    renaming,
    sample_permutation,
)
from vlm.fetch.owmm_schema import parse_reply

SEED = 0  # train split
LINE = re.compile(r"^Step (\d+): (search_scene_frame\(\d+\)|(nav_to_point|pick|place)\(\[[0-9., ]+\]\)|invalid reply)"
                  r" -> \S.*$")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(scenario_path("pick_place"), overrides={"agent": "expert"})


@pytest.fixture(scope="module")
def episode0(scenario):
    return run_kinematic_episode(episode=make_episode(SEED), scenario=scenario)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("fetch_ds")
    manifest = generate(split="train", episodes=2, out=d, in_process=True)
    return d, manifest


def test_the_kinematic_expert_completes_a_train_episode_from_search_to_place(episode0):
    r = episode0
    actions = [d.parsed.action for d in r.decisions]
    assert r.completed and r.reason == "placed", r.reason
    assert actions[0] == "search_scene_frame" and actions[-1] == "place"
    i_pick = actions.index("pick")
    assert "nav_to_point" in actions[:i_pick] and "search_scene_frame" in actions[i_pick:]
    assert "nav_to_point" in actions[i_pick:]
    g = r.pose_graph
    searched = [d.parsed.frame for d in r.decisions if d.parsed.action == "search_scene_frame"]
    assert searched == [g.index_of("start_receptacle"), g.index_of("goal_receptacle")]
    last = r.decisions[-1].status_after
    assert last.placed and not last.holding and last.history[-1].endswith("-> place succeeded: the object was released")
    assert r.decisions[i_pick].status_after.history[-1].endswith("-> pick succeeded: holding the object")


def test_outcome_and_history_lines_have_the_dispatchers_form(episode0, kin):
    r = episode0
    history = r.decisions[-1].status_after.history
    assert len(history) == len(r.decisions)
    for k, (line, d) in enumerate(zip(history, r.decisions), start=1):
        m = LINE.match(line)
        assert m and int(m.group(1)) == k, line
        assert d.outcomes == history[:k - 1]  # what the agent saw: the lines before its decision
    # The real ActionDispatcher, given the same actions, writes the same lines and sends the
    # base to the point whose goal spot (the planner's path end) is the kinematic base.
    K = r.intrinsics
    system = ActionDispatcher(pose_graph=r.pose_graph, kinematics=kin, intrinsics=K)
    context = system.CreateDefaultContext()
    depth = ImageDepth32F(K.width, K.height)
    depth.mutable_data[:, :, 0] = r.decisions[0].depth
    x = np.concatenate([start_positions(kin, r.episode.start_pose), np.zeros(kin.plant.num_velocities())])
    for port, value in (("depth_image", depth), ("robot_state", x), ("nav_state", NavState()),
                        ("arm_state", ArmState())):
        system.GetInputPort(port).FixValue(context, value)
    simulator = Simulator(system, context)
    first, second = r.decisions[0], r.decisions[1]
    assert first.parsed.action == "search_scene_frame" and second.parsed.action == "nav_to_point"
    system.GetInputPort("action").FixValue(context, AgentAction(seq=1, reply=first.reply, parsed=first.parsed))
    advance(simulator, 0.01)
    assert out(system, context, "status").history == first.status_after.history
    system.GetInputPort("action").FixValue(context, AgentAction(seq=2, reply=second.reply, parsed=second.parsed))
    advance(simulator, 0.03)
    p_W = np.asarray(out(system, context, "nav_command").p_W)
    grid = OccupancyGrid(home=r.episode.home)
    p = NavParams()
    planner = GridPlanner(grid=grid, res=p.plan_res, wall_clearance=p.wall_clearance, wall_penalty=p.wall_penalty,
                          goal_wall_clearance=p.goal_wall_clearance, goal_slack=p.goal_slack)
    end = planner.plan(np.asarray(r.episode.start_pose[:2]), p_W, max_goal_distance=p.max_goal_distance)[-1]
    outcome = second.status_after.outcome
    assert outcome.text() == f"navigation succeeded: base at ({end[0]:.2f}, {end[1]:.2f}) facing the point"
    system.GetInputPort("nav_state").FixValue(context, NavState(seq=2, active=False, result=outcome, success=True))
    advance(simulator, 0.03)
    assert out(system, context, "status").history == second.status_after.history


def test_the_goal_point_is_where_the_planned_path_ends():
    ep = make_episode(3)
    grid = OccupancyGrid(home=ep.home)
    p = NavParams()
    planner = GridPlanner(grid=grid, res=p.plan_res, wall_clearance=p.wall_clearance, wall_penalty=p.wall_penalty,
                          goal_wall_clearance=p.goal_wall_clearance, goal_slack=p.goal_slack)
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = ep.home.bounds
    for f in ep.home.furniture[:6]:
        start = rng.uniform((x0, y0), (x1, y1))
        target = (f.x, f.y, f.height)
        path = planner.plan(start, target, max_goal_distance=p.max_goal_distance)
        goal = planner.goal_point(start, target, max_goal_distance=p.max_goal_distance)
        assert (path is None) == (goal is None)
        if path is not None:
            np.testing.assert_array_equal(path[-1], goal)


def test_the_render_world_renders_the_stations_scene_frames(episode0, scenario):
    from diagrams.fetch.station import build_fetch_station

    ep = episode0.episode
    grid = OccupancyGrid(home=ep.home)
    specs = sample_frame_specs(ep, grid, choose_place_spot(ep, grid))
    specs = [s for s in specs if s.kind == "start_receptacle"] + [s for s in specs if s.kind == "random"][:1]
    station = render_pose_graph(build_fetch_station(episode=ep, scenario=scenario), specs,
                                kinematics=shared_kinematics())
    renderer = KinematicRenderer(episode=ep, scenario=scenario, kinematics=shared_kinematics())
    mine = renderer.scene_frames(specs)
    for a, b in zip(station.frames, mine.frames):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.X_WC, b.X_WC)
    a, b = station.frames[0], mine.frames[0]  # the receptacle frame: depth and labels too
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.label, b.label)
    assert mine.frames[1].depth is None  # a random frame: RGB only


def test_per_sample_shuffling_renames_the_gold_frame_and_every_frame_id(dataset):
    d, manifest = dataset
    assert manifest["episodes"] == 2 and manifest["decisions"] >= 10 and not manifest["generator"]["not_completed"]
    for shard in iter_shards(d):
        for i, s in enumerate(shard.samples):
            perm = shard.perm[i].tolist()
            assert perm == sample_permutation(s["seed"], s["step"])
            kinds = shard.episodes[shard.episode[i]]["kinds"]
            images = shard.images(i)
            stored = shard.frames[shard.episode[i]]
            kind_of = {k + 1: kinds[j] for k, j in enumerate(perm)}  # the sample's Image-k -> kind
            reply = json.loads(s["reply"])
            if s["action"] == "search_scene_frame":
                assert reply["action_information"] == s["frame"]
                assert kind_of[s["frame"]] in ("start_receptacle", "goal_receptacle")
                want = "goal_receptacle" if any("pick succeeded" in o for o in s["outcomes"]) else "start_receptacle"
                assert kind_of[s["frame"]] == want
                np.testing.assert_array_equal(images[s["frame"] - 1], stored[kinds.index(want)])
                assert f"Image-{s['frame']}" in reply["reasoning"]
            if s["box_image"] > 0:  # a nav box in the frame the previous search retrieved
                assert s["outcomes"][-1].startswith(f"Step {s['step'] - 1}: search_scene_frame({s['box_image']}) ->")
                assert s["outcomes"][-1].endswith(f"refers to Image-{s['box_image']}")
                assert kind_of[s["box_image"]] in ("start_receptacle", "goal_receptacle")
                assert f"Image-{s['box_image']}" in reply["reasoning"]
            for text in s["outcomes"]:  # every frame named in the history is a receptacle's
                for k in re.findall(r"search_scene_frame\((\d)\)|scene frame (\d)|Image-(\d)", text):
                    ids = {int(v) for v in k if v}
                    assert all(kind_of[j] != "random" for j in ids), text
            assert s["history"].endswith(s["outcomes"][-1]) if s["outcomes"] else s["history"] == ""


def test_frame_ids_are_renamed_in_texts_and_replies_but_nothing_else():
    new = renaming([7, 6, 5, 4, 3, 2, 1, 0])  # episode frame j -> sample frame 9 - j
    line = "Step 2: search_scene_frame(3) -> retrieved scene frame 3; the next nav_to_point box refers to Image-3"
    assert rename_text(line, new) == ("Step 2: search_scene_frame(6) -> retrieved scene frame 6; the next "
                                      "nav_to_point box refers to Image-6")
    assert rename_text("Image-9 is the head view; failed: there is no scene frame 12", new) == \
        "Image-9 is the head view; failed: there is no scene frame 12"
    reply = json.dumps({"reasoning": "Image-1 shows it.", "action": "search_scene_frame", "action_information": 1,
                        "summarization": "looking"})
    assert json.loads(rename_reply(reply, new)) == {"reasoning": "Image-8 shows it.", "action": "search_scene_frame",
                                                    "action_information": 8, "summarization": "looking"}


def test_the_same_seeds_give_identical_samples(dataset, tmp_path):
    d, manifest = dataset
    again = generate(split="train", episodes=2, out=tmp_path, in_process=True)
    assert again["decisions"] == manifest["decisions"]
    for a, b in zip(iter_shards(d), iter_shards(tmp_path)):
        for name in ("frames", "ego", "ego_depth", "episode", "perm"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
        assert json.dumps(a.samples) == json.dumps(b.samples) and a.episodes == b.episodes


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("argv, words", [
    (["dataset", "fetch", "--split", "nope", "--episodes", "2"], ["--split", "nope"]),
    (["dataset", "fetch", "--episodes", "0"], ["--episodes"]),
    (["dataset", "fetch", "--episodes", "100001"], ["--episodes"]),
    (["dataset", "fetch", "--split", "val", "--episodes", "5", "--offset", "99999"], ["--offset"]),
    (["dataset", "fetch", "--episodes", "2", "--workers", "0"], ["--workers"]),
    (["dataset", "fetch"], ["--episodes"]),
    (["dataset", "fetch", "--episodes", "2", "--n", "3"], ["--n", "Fetch"]),
    (["dataset", "--n", "3", "--seed", "1000000", "--episodes", "2"], ["--episodes", "G1"]),
    (["dataset", "spot", "--n", "3"], ["spot"]),
    (["export-owmm", "--split", "nope"], ["--split"]),
])
def test_dataset_cli_errors_are_one_line(argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = _one_line(capsys)
    for w in words:
        assert w in err
    assert not (tmp_path / "out").exists()


def test_export_owmm_writes_nine_image_samples_whose_replies_parse(tmp_path):
    result = export_owmm(episodes=1, split="train", out=tmp_path, in_process=True)
    lines = (tmp_path / "owmm_train.jsonl").read_text().splitlines()
    assert result["successful"] == 1 and result["samples"] == len(lines) >= 5
    for line in lines:
        s = json.loads(line)
        assert len(s["image"]) == 9 and all((tmp_path / p).is_file() for p in s["image"])
        assert len(set(s["image"][:8])) == 8 and "ego_" in s["image"][8]
        human, gpt = s["conversations"]
        assert human["from"] == "human" and human["value"].count("<image>") == 9
        parsed = parse_reply(gpt["value"])
        assert parsed.ok and parsed.action == s["action"]
        if parsed.action == "search_scene_frame":
            assert parsed.frame == s["frame"]
    from PIL import Image

    assert Image.open(tmp_path / json.loads(lines[0])["image"][8]).size == (640, 480)
