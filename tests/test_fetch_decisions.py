"""The decision layer in a minimal scene with a replay agent: invalid replies become history
entries (never exceptions), search_scene_frame selects the frame the next nav box refers to,
dead loops are detected, and the pose graph has eight frames as the issue defines them."""
from __future__ import annotations

import json
import math

import numpy as np

from diagrams.fetch.run import run_episode
from scenarios.fetch.homes import make_episode, single_table_episode
from scenarios.fetch.schema import FetchScenario
from vlm.fetch.observation import ReplayPolicy


def reply(action, info):
    return json.dumps({"reasoning": "", "action": action, "action_information": info, "summarization": ""})


def small_scenario(**kw):
    sc = FetchScenario(**kw)
    sc.camera.width, sc.camera.height = 160, 120
    return sc


def test_invalid_replies_are_reported_in_the_history_and_the_run_goes_on():
    replies = ["I think I should pick the mug", reply("search_scene_frame", 9), reply("pick", [1, 2, 3]),
               '{"reasoning": "x", "action": "pick", "action_info', reply("search_scene_frame", 2)]
    s = run_episode(episode=single_table_episode(), scenario=small_scenario(max_steps=5),
                    policy=ReplayPolicy(replies))
    h = s["history"]
    assert len(h) == 5 and s["steps"] == 5
    assert "invalid reply (not_json)" in h[0]
    assert "invalid reply (out_of_range)" in h[1]
    assert "invalid reply (bad_box)" in h[2]
    assert "invalid reply (truncated)" in h[3]
    assert "retrieved scene frame 2" in h[4]
    assert s["done_reason"] == "decision budget spent" and not s["success_strict"]


def test_the_same_action_three_times_in_a_row_is_a_dead_loop():
    s = run_episode(episode=single_table_episode(), scenario=small_scenario(max_steps=10),
                    policy=ReplayPolicy([reply("search_scene_frame", 1)] * 10))
    assert s["dead_loop"] and s["done_reason"] == "dead loop"
    assert s["steps"] == 3


def test_place_without_holding_anything_fails_cleanly():
    s = run_episode(episode=single_table_episode(), scenario=small_scenario(max_steps=1),
                    policy=ReplayPolicy([reply("place", "<box>[[400, 400, 600, 600]]</box>")]))
    assert "not holding" in s["history"][0]


def test_pose_graph_has_two_receptacle_frames_and_six_random_ones_two_metres_away():
    from diagrams.fetch.pipeline import build_fetch_pipeline

    ep = make_episode(900010)
    st = build_fetch_pipeline(episode=ep, scenario=small_scenario(), policy=ReplayPolicy([]))
    graph = st.scene_frames
    assert [f.index for f in graph.frames] == list(range(1, 9))
    kinds = [f.spec.kind for f in graph.frames]
    assert kinds.count("start_receptacle") == 1 and kinds.count("goal_receptacle") == 1
    anchors = [np.array(f.spec.base[:2]) for f in graph.frames if f.spec.kind != "random"]
    for f in graph.frames:
        assert f.rgb.shape == (120, 160, 3) and f.depth.shape == (120, 160) and f.X_WC.shape == (4, 4)
        assert st.grid.is_free(f.spec.base[:2])
        if f.spec.kind == "random":
            assert min(np.linalg.norm(np.array(f.spec.base[:2]) - a) for a in anchors) >= 2.0
    # The receptacle frames show their receptacle; the start frame shows the target object.
    start = graph.frame(graph.index_of("start_receptacle"))
    goal = graph.frame(graph.index_of("goal_receptacle"))
    assert (start.label == int(st.station.object_bodies[ep.target].index())).sum() > 0
    assert (goal.label == int(st.station.furniture_bodies[ep.goal_receptacle].index())).sum() > 100
    # The camera pose is the one Drake rendered from: the frame's depth matches the geometry.
    assert np.isfinite(goal.depth).sum() > 0.5 * goal.depth.size


def test_nav_box_after_search_scene_frame_refers_to_that_frame():
    # In the minimal scene frame k shows the table; a box at the table's pixels in frame k
    # must send the robot to the table (not to wherever that box falls in the head view).
    from diagrams.fetch.pipeline import build_fetch_pipeline
    from skills.fetch.expert import label_box
    from vlm.fetch.owmm_schema import pixels_to_box

    ep = single_table_episode(start_pose=(1.0, 1.0, math.pi))  # facing away from the table
    sc = small_scenario(max_steps=2)
    probe = build_fetch_pipeline(episode=ep, scenario=sc, policy=ReplayPolicy([]))
    graph = probe.scene_frames
    k = graph.index_of("start_receptacle")
    (u1, v1, u2, v2), _ = label_box(graph.frame(k).label, int(probe.station.object_bodies[ep.target].index()))
    box = pixels_to_box(u1, v1, u2, v2, 160, 120)
    s = run_episode(episode=ep, scenario=sc,
                    policy=ReplayPolicy([reply("search_scene_frame", k), reply("nav_to_point", list(box))]))
    assert "navigation succeeded" in s["history"][1], s["history"]
    assert s["stages"]["at_object"]


def test_scene_frames_enter_the_diagram_frozen_through_a_source_feeding_agent_and_dispatcher():
    import dataclasses

    import pytest

    from diagrams.fetch.pipeline import build_fetch_pipeline

    st = build_fetch_pipeline(episode=single_table_episode(), scenario=small_scenario(), policy=ReplayPolicy([]))
    graph = st.scene_frames
    assert isinstance(graph.frames, tuple) and len(graph.frames) == 8
    with pytest.raises(dataclasses.FrozenInstanceError):
        graph.frames = ()
    with pytest.raises(ValueError):
        graph.frames[0].rgb[0, 0, 0] = 1  # read-only arrays
    diagram = st.diagram
    source = diagram.GetSubsystemByName("scene_frames")
    context = diagram.CreateDefaultContext()
    assert source.get_output_port().Eval(source.GetMyContextFromRoot(context)) is graph
    for name in ("agent", "dispatcher"):
        port = diagram.GetSubsystemByName(name).get_scene_frames_input_port()
        assert port.Eval(port.get_system().GetMyContextFromRoot(context)) is graph
    # The path is in the diagram's picture.
    dot = diagram.GetGraphvizString(max_depth=1)
    assert "scene_frames" in dot
