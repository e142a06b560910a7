"""The episode monitor's success definitions on hand-made world states."""
from __future__ import annotations

from types import SimpleNamespace

import pytest
from pydrake.math import RigidTransform

from diagrams.fetch.pipeline import build_fetch_pipeline
from scenarios.fetch.homes import single_table_episode
from scenarios.fetch.schema import FetchScenario
from skills.fetch.types import AgentAction, DispatchStatus, StageFlags
from vlm.fetch.observation import ReplayPolicy


@pytest.fixture(scope="module")
def station():
    """The plant, objects and episode of a pipeline with a replay agent, and its EpisodeMonitor."""
    sc = FetchScenario()
    sc.camera.width, sc.camera.height = 64, 48
    pipeline = build_fetch_pipeline(episode=single_table_episode(), scenario=sc, policy=ReplayPolicy([]))
    st = pipeline.station
    return SimpleNamespace(plant=st.plant, object_bodies=st.object_bodies, episode=st.episode,
                           monitor=pipeline.diagram.GetSubsystemByName("monitor"))


def world_with_object_at(station, p):
    plant = station.plant
    ctx = plant.CreateDefaultContext()
    plant.SetFreeBodyPose(ctx, station.object_bodies["object_0"], RigidTransform(p))
    return plant.GetPositionsAndVelocities(ctx)


def evaluate(station, p, placed=True):
    status = DispatchStatus(seq=6, placed=placed, history=("x",) * 6, keys=tuple(("k", i) for i in range(6)))
    flags, _ = station.monitor.evaluate(world_with_object_at(station, p), status, AgentAction(seq=6), StageFlags(),
                                        10.0, -1.0)
    return flags


def test_object_resting_on_the_goal_surface_is_a_strict_and_lenient_success(station):
    shelf = station.episode.home.furniture_named("kitchen shelf")
    f = evaluate(station, [shelf.x + 0.05, shelf.y, shelf.height + 0.095 / 2])
    assert f.success_strict and f.success_lenient and f.placed


def test_object_dropped_on_the_floor_near_the_goal_is_lenient_only(station):
    shelf = station.episode.home.furniture_named("kitchen shelf")
    f = evaluate(station, [shelf.x + 1.0, shelf.y, 0.095 / 2])
    assert not f.success_strict and f.success_lenient


def test_object_far_from_the_goal_is_no_success(station):
    f = evaluate(station, [4.5, 4.5, 0.095 / 2])
    assert not f.success_strict and not f.success_lenient


def test_lenient_needs_a_finished_place_action(station):
    shelf = station.episode.home.furniture_named("kitchen shelf")
    f = evaluate(station, [shelf.x + 1.0, shelf.y, 0.095 / 2], placed=False)
    assert not f.success_lenient


def test_no_stage_progress_for_too_many_decisions_is_a_dead_loop(station):
    status = DispatchStatus(seq=12, keys=tuple(("k", i) for i in range(12)))
    flags, _ = station.monitor.evaluate(world_with_object_at(station, [4.5, 4.5, 0.05]), status, AgentAction(seq=12),
                                        StageFlags(), 10.0, -1.0)
    assert flags.dead_loop and "without reaching a new stage" in flags.dead_loop_reason
