"""The observation boundary (skills/fetch/policies.py, systems/fetch/agent.py): a learned or
external policy sees the instruction, the scene frames' RGB, the head RGB-D and the text
history, and cannot reach the label image, the plant state or the pose graph."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from skills.fetch.policies import (
    FrameView,
    Observation,
    PrivilegedObservation,
    make_observation,
)
from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import DispatchStatus
from tests.fetch_system_fixtures import advance, out
from tests.test_fetch_decision_systems import (
    IMAGE_H,
    IMAGE_W,
    PICK_REPLY,
    _Recorder,
    _scene_frame,
    make_agent,
)

SECRET_LABEL = 4242  # a label value that appears nowhere but the label images


def _reachable(obj, seen=None):
    """Every object reachable from `obj` through dataclass fields, attributes, containers
    and array bases (what a policy could walk to)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float, bool, type(None))):
        return
    seen.add(id(obj))
    yield obj
    children = []
    if isinstance(obj, np.ndarray):
        children = [obj.base] if obj.base is not None else []
    elif isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple, set, frozenset)):
        children = list(obj)
    else:
        if dataclasses.is_dataclass(obj):
            children += [getattr(obj, f.name) for f in dataclasses.fields(obj)]
        children += list(getattr(obj, "__dict__", {}).values())
    for c in children:
        yield from _reachable(c, seen)


class _Learned:
    def __init__(self):
        self.seen = []

    def decide(self, observation):
        self.seen.append(observation)
        return PICK_REPLY


def _graph_with_secret_labels():
    frames = []
    for k in (1, 2):
        f = _scene_frame(k, np.eye(4) * (k + 1), 2.0 + k)
        f.label[:] = SECRET_LABEL
        f.rgb[:] = 10 * k
        frames.append(f)
    return PoseGraph(frames=frames)


def test_learned_policy_decides_without_the_label_image_or_plant_state_inputs(kin):
    # label_image and world_state are left unconnected: evaluating either would raise.
    policy = _Learned()
    system, context, simulator = make_agent(kin, policy, ground_truth=False)
    system.GetInputPort("scene_frames").FixValue(context, _graph_with_secret_labels())
    advance(simulator, 0.01)
    a = out(system, context, "action")
    assert a.seq == 1 and a.parsed.ok and a.parsed.action == "pick"
    (obs,) = policy.seen
    assert type(obs) is Observation


def test_learned_policy_cannot_reach_labels_plant_state_or_pose_graph(kin):
    policy = _Learned()
    system, context, simulator = make_agent(kin, policy)  # ground truth connected, all the same
    system.GetInputPort("scene_frames").FixValue(context, _graph_with_secret_labels())
    advance(simulator, 0.01)
    (obs,) = policy.seen
    assert {f.name for f in dataclasses.fields(obs)} == {
        "step", "instruction", "frames", "rgb", "depth", "outcomes", "summaries"}
    forbidden = (PoseGraph, PrivilegedObservation, DispatchStatus, type(system), type(context))
    for thing in _reachable(obs):
        assert not isinstance(thing, forbidden), type(thing)
        if isinstance(thing, np.ndarray):
            assert thing.dtype in (np.uint8, np.float32), thing.dtype  # images only
            assert not np.any(thing == SECRET_LABEL)
            assert thing.shape[-1:] != (7,)  # not the world-state vector
    assert [f.index for f in obs.frames] == [1, 2]
    assert all(type(f) is FrameView and np.all(f.rgb == 10 * f.index) for f in obs.frames)
    assert obs.rgb.shape == (IMAGE_H, IMAGE_W, 3) and obs.depth.shape == (IMAGE_H, IMAGE_W)
    with pytest.raises(ValueError):
        obs.rgb[0, 0, 0] = 1  # read-only copies
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.step = 2


def test_recorder_of_a_learned_policy_gets_no_ground_truth(kin):
    recorder = _Recorder()
    system, context, simulator = make_agent(kin, _Learned(), on_decision=recorder, ground_truth=False)
    advance(simulator, 0.01)
    ((full, action),) = recorder.calls
    assert full.label is None and full.world_state is None and action.seq == 1


def test_history_carries_outcomes_and_the_policys_own_summaries(kin):
    search = json.dumps({"reasoning": "r", "action": "search_scene_frame", "action_information": 2,
                         "summarization": "Looking for the table."})
    replies = iter([search, "not json at all", PICK_REPLY])

    class Policy(_Learned):
        def decide(self, observation):
            self.seen.append(observation)
            return next(replies)

    policy = Policy()
    system, context, simulator = make_agent(kin, policy)
    advance(simulator, 0.01)
    outcomes = ("Step 1: search_scene_frame(2) -> retrieved scene frame 2",)
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=1, history=outcomes))
    advance(simulator, 0.05)
    outcomes += ("Step 2: invalid reply -> invalid reply (not_json)",)
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=2, history=outcomes))
    advance(simulator, 0.05)
    first, second, third = policy.seen
    assert first.outcomes == () and first.summaries == () and first.history_text() == ""
    assert second.summaries == ("Looking for the table.",) and second.outcomes == outcomes[:1]
    assert second.history_text() == "Looking for the table. " + outcomes[0]
    assert third.summaries == ("Looking for the table.", "") and third.outcomes == outcomes
    assert third.history_text() == outcomes[1]


def test_make_observation_keeps_only_index_and_rgb_of_scene_frames():
    f = _scene_frame(3, np.eye(4), 1.0)
    obs = make_observation(step=1, instruction="x", frames=[f], rgb=np.zeros((4, 4, 3), np.uint8),
                           depth=np.ones((4, 4), np.float32))
    (view,) = obs.frames
    assert view.index == 3 and not hasattr(view, "label") and not hasattr(view, "depth")
    assert view.rgb is not f.rgb and not view.rgb.flags.writeable


def test_agent_times_each_decide_and_sums_the_times(kin):
    import time as _time

    class Slow(_Learned):
        def decide(self, observation):
            _time.sleep(0.02)
            return super().decide(observation)

    system, context, simulator = make_agent(kin, Slow(), ground_truth=False)
    advance(simulator, 0.01)
    first = out(system, context, "action")
    assert first.decide_seconds >= 0.02 and first.decide_seconds_total == first.decide_seconds
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=1, history=("Step 1: pick -> ok",)))
    advance(simulator, 0.05)
    second = out(system, context, "action")
    assert second.seq == 2 and second.decide_seconds >= 0.02
    assert second.decide_seconds_total == pytest.approx(first.decide_seconds + second.decide_seconds)
