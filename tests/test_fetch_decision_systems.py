"""Unit tests of the Fetch's decision-layer LeafSystems (action dispatcher, episode
monitor, OWMM agent), one system at a time: each is built alone (no station), its inputs are
fixed, its outputs evaluated, and its events run by a short Simulator on the system alone.

After `Simulator.AdvanceTo(t)` the periodic updates at 0, h, ..., < t have run (an update at
exactly t runs at the start of the next advance).
"""

import json
import math

import numpy as np
import pytest
from fetch_system_fixtures import (
    advance,
    out,
    robot_x,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from models.fetch.robot import (
    CARRY,
    FetchKinematics,
    add_fetch,
)
from scenarios.fetch.homes import single_table_episode
from skills.fetch.geometry import Intrinsics, estimate_grasp, head_look_at
from skills.fetch.pose_graph import FrameSpec, PoseGraph, SceneFrame
from skills.fetch.types import (
    AgentAction,
    ArmState,
    DispatchStatus,
    NavState,
)
from systems.fetch.agent import OwmmAgent
from systems.fetch.dispatcher import ActionDispatcher
from systems.fetch.monitor import EpisodeMonitor
from vlm.fetch.actions import ActionResult, Outcome
from vlm.fetch.observation import ReplayPolicy
from vlm.fetch.owmm_schema import (
    ParsedAction,
    ParseError,
    box_to_pixels,
    parse_reply,
    pixels_to_box,
)

# -- ActionDispatcher ----------------------------------------------------------------------
W, H = 320, 240
K = Intrinsics.from_fov_y(W, H, math.radians(50.0))
TABLE = ((0.5, -0.6, 0.71), (1.3, 0.6, 0.75))  # top at 0.75
BLOCK_CENTRE, BLOCK_HALF = (0.75, 0.05), (0.025, 0.04, 0.05)  # 5 x 8 x 10 cm, standing on the table
BLOCK = ((BLOCK_CENTRE[0] - BLOCK_HALF[0], BLOCK_CENTRE[1] - BLOCK_HALF[1], 0.75),
         (BLOCK_CENTRE[0] + BLOCK_HALF[0], BLOCK_CENTRE[1] + BLOCK_HALF[1], 0.75 + 2 * BLOCK_HALF[2]))
FLOOR = ((-20.0, -20.0, -0.05), (20.0, 20.0, 0.0))


def render_depth(X_WC: np.ndarray, boxes) -> np.ndarray:
    """Depth (along +z_C) of a scene of axis-aligned boxes [(lo, hi)], by ray casting; inf
    where a ray hits nothing."""
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    d_C = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones_like(uu)], axis=-1)
    d_W = d_C @ X_WC[:3, :3].T  # z_C component 1: the ray parameter is the depth
    o = X_WC[:3, 3]
    depth = np.full(uu.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            t1, t2 = (np.asarray(lo) - o) / d_W, (np.asarray(hi) - o) / d_W
            t_in = np.max(np.minimum(t1, t2), axis=-1)
            t_out = np.min(np.maximum(t1, t2), axis=-1)
            hit = (t_out >= t_in) & (t_in > 0)
            depth = np.where(hit & (t_in < depth), t_in, depth)
    return depth.astype(np.float32)


def depth_image(depth: np.ndarray) -> ImageDepth32F:
    image = ImageDepth32F(depth.shape[1], depth.shape[0])
    image.mutable_data[:, :, 0] = depth
    return image


def box_around(X_WC, lo, hi, margin=3):
    """The 0..1000 box of the pixels an axis-aligned world box covers (plus a margin)."""
    X_CW = np.linalg.inv(X_WC)
    uv = []
    for c in np.array(np.meshgrid(*zip(lo, hi))).T.reshape(-1, 3):
        p_C = X_CW[:3, :3] @ c + X_CW[:3, 3]
        uv.append((K.fx * p_C[0] / p_C[2] + K.cx, K.fy * p_C[1] / p_C[2] + K.cy))
    uv = np.array(uv)
    u1, v1 = np.floor(uv.min(axis=0)).astype(int) - margin
    u2, v2 = np.ceil(uv.max(axis=0)).astype(int) + margin + 1
    return pixels_to_box(max(u1, 0), max(v1, 0), min(u2, W), min(v2, H), W, H)


def looking_at_the_table():
    pan, tilt = head_look_at(np.zeros(2), 0.0, CARRY[0], (*BLOCK_CENTRE, 0.8))
    return robot_x(head=(pan, tilt))


def reply(action, info):
    return json.dumps({"reasoning": "r", "action": action, "action_information": info, "summarization": "s"})


def agent_action(seq, action, info):
    text = reply(action, info)
    parsed = parse_reply(text)
    assert isinstance(parsed, ParsedAction), parsed
    return AgentAction(seq=seq, reply=text, parsed=parsed)


def box_text(box):
    return "<box>[[" + ", ".join(f"{v:g}" for v in box) + "]]</box>"


def make_dispatcher(kin, *, x, depth, graph=None):
    system = ActionDispatcher(pose_graph=graph or PoseGraph(), kinematics=kin, intrinsics=K)
    context = system.CreateDefaultContext()
    system.GetInputPort("action").FixValue(context, AgentAction())
    system.GetInputPort("depth_image").FixValue(context, depth_image(depth))
    system.GetInputPort("robot_state").FixValue(context, x)
    system.GetInputPort("nav_state").FixValue(context, NavState())
    system.GetInputPort("arm_state").FixValue(context, ArmState())
    return system, context, Simulator(system, context)


def backprojected_centre(X_WC, box, depth):
    u1, v1, u2, v2 = box_to_pixels(box, W, H)
    uc, vc = 0.5 * (u1 + u2 - 1), 0.5 * (v1 + v2 - 1)
    p_C = np.array([(uc - K.cx) / K.fx * depth, (vc - K.cy) / K.fy * depth, depth])
    return X_WC[:3, :3] @ p_C + X_WC[:3, 3]


def test_dispatcher_does_nothing_without_an_action(kin):
    system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0))
    advance(simulator, 0.1)
    assert out(system, context, "status") == DispatchStatus()
    assert out(system, context, "nav_command").seq == 0 and out(system, context, "arm_command").seq == 0


def test_dispatcher_turns_an_invalid_reply_into_a_failure_in_its_status_and_history(kin):
    system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0))
    parsed = parse_reply("I would pick up the mug.")
    assert isinstance(parsed, ParseError) and parsed.kind == "not_json"
    system.GetInputPort("action").FixValue(context, AgentAction(seq=1, reply="I would pick up the mug.", parsed=parsed))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert status.seq == 1 and not status.busy
    assert status.outcome.text() == parsed.message and status.outcome.text().startswith("invalid reply (not_json)")
    assert status.history == (f"Step 1: invalid reply -> {parsed.message}",)
    assert status.keys == (("invalid", "not_json"),)
    assert out(system, context, "nav_command").seq == 0 and out(system, context, "arm_command").seq == 0
    advance(simulator, 0.1)  # the same action is not run twice
    assert len(out(system, context, "status").history) == 1


def test_dispatcher_sends_a_nav_box_to_its_backprojected_point_and_reports_the_outcome(kin):
    x = robot_x(base=(1.0, 2.0, 0.5), head=(0.2, 0.3))
    system, context, simulator = make_dispatcher(kin, x=x, depth=np.full((H, W), 2.0))
    box = (400, 300, 600, 500)
    system.GetInputPort("action").FixValue(context, agent_action(1, "nav_to_point", box_text(box)))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert status.busy and status.seq == 0 and status.history == ()
    cmd = out(system, context, "nav_command")
    X_WC = kin.X_WC(x[:15]).GetAsMatrix4()
    assert cmd.seq == 1
    np.testing.assert_allclose(cmd.p_W, backprojected_centre(X_WC, box, 2.0), atol=1e-5)
    advance(simulator, 0.1)  # the skill is still running
    assert out(system, context, "status").busy
    result = "navigation succeeded: base at (2.00, 3.00) facing the point"
    system.GetInputPort("nav_state").FixValue(context, NavState(seq=1, active=False, success=True,
                                                                result=ActionResult.nav_succeeded(2.0, 3.0)))
    advance(simulator, 0.05)
    status = out(system, context, "status")
    assert status.seq == 1 and not status.busy and status.outcome.text() == result
    assert status.history == (f"Step 1: nav_to_point([400, 300, 600, 500]) -> {result}",)
    assert status.keys == (("nav_to_point", None, (400.0, 300.0, 600.0, 500.0)),)


def test_dispatcher_nav_box_without_depth_fails_without_moving(kin):
    system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), np.inf))
    system.GetInputPort("action").FixValue(context, agent_action(1, "nav_to_point", box_text((400, 300, 600, 500))))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert status.seq == 1 and not status.busy
    assert status.outcome.text() == "navigation failed: no depth at the box centre in the current view"
    assert out(system, context, "nav_command").seq == 0


def _scene_frame(index, X_WC, depth):
    spec = FrameSpec(base=(0.0, 0.0, 0.0), head=(0.0, 0.5), torso=0.3, kind="random", look_at=(1.0, 0.0, 0.0))
    return SceneFrame(index=index, spec=spec, X_WC=X_WC, rgb=np.zeros((H, W, 3), np.uint8),
                      depth=np.full((H, W), depth, np.float32), label=np.zeros((H, W), np.int32))


@pytest.mark.parametrize("source", ["constructor", "scene_frames input"])
def test_dispatcher_nav_box_after_a_scene_frame_search_refers_to_that_frame(kin, source):
    X_2 = RigidTransform(RotationMatrix.MakeXRotation(-2.0), [4.0, 1.0, 1.2]).GetAsMatrix4()
    graph = PoseGraph(frames=[_scene_frame(1, np.eye(4), 9.0), _scene_frame(2, X_2, 3.0)])
    if source == "constructor":  # standalone: the constructor's pose graph
        system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0), graph=graph)
    else:  # in the diagram: the episode's frames on the input (over the constructor's)
        system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0))
        system.GetInputPort("scene_frames").FixValue(context, graph)
    system.GetInputPort("action").FixValue(context, agent_action(1, "search_scene_frame", 2))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert status.seq == 1 and not status.busy and status.reference_frame == 2
    assert status.outcome.text() == "retrieved scene frame 2; the next nav_to_point box refers to Image-2"
    assert out(system, context, "nav_command").seq == 0  # the robot does not move
    box = (100, 200, 300, 400)
    system.GetInputPort("action").FixValue(context, agent_action(2, "nav_to_point", box_text(box)))
    advance(simulator, 0.02)
    cmd = out(system, context, "nav_command")
    assert cmd.seq == 2
    np.testing.assert_allclose(cmd.p_W, backprojected_centre(X_2, box, 3.0), atol=1e-5)
    assert out(system, context, "status").reference_frame == 0  # back to the ego view


def test_dispatcher_search_for_a_missing_scene_frame_fails(kin):
    system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0))
    system.GetInputPort("action").FixValue(context, agent_action(1, "search_scene_frame", 3))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert (status.seq == 1 and status.outcome.text() == "failed: there is no scene frame 3"
            and status.reference_frame == 0)


def test_dispatcher_refuses_a_place_when_not_holding(kin):
    system, context, simulator = make_dispatcher(kin, x=robot_x(), depth=np.full((H, W), 2.0))
    system.GetInputPort("action").FixValue(context, agent_action(1, "place", box_text((400, 300, 600, 500))))
    advance(simulator, 0.01)
    status = out(system, context, "status")
    assert status.outcome.text() == "place failed: the robot is not holding anything"
    assert out(system, context, "arm_command").seq == 0


def test_dispatcher_turns_a_pick_box_into_an_arm_command_at_the_grasp_point_then_a_place(kin):
    x = looking_at_the_table()
    X_WC = kin.X_WC(x[:15]).GetAsMatrix4()
    depth = render_depth(X_WC, [FLOOR, TABLE, BLOCK])
    system, context, simulator = make_dispatcher(kin, x=x, depth=depth)
    box = box_around(X_WC, *BLOCK)
    system.GetInputPort("action").FixValue(context, agent_action(1, "pick", box_text(box)))
    advance(simulator, 0.01)
    cmd = out(system, context, "arm_command")
    assert cmd.seq == 1 and cmd.kind == "pick" and out(system, context, "status").busy
    # Exactly what grounding the box in this depth image gives ...
    g = estimate_grasp(K, X_WC, depth, box, base_yaw=0.0, robot_xy=(0.0, 0.0))
    assert cmd.p_W == g.p_WG and cmd.yaw == g.yaw and cmd.clear_z == g.clear_z
    assert cmd.grip_above_bottom == pytest.approx(g.p_WG[2] - g.surface_z)
    # ... which is the block: its centre, 3.5 cm under its top, fingers closing across its
    # short (x) side, nothing beside it to clear.
    top = BLOCK[1][2]
    np.testing.assert_allclose(cmd.p_W, (*BLOCK_CENTRE, top - 0.035), atol=0.006)
    assert abs(math.sin(cmd.yaw)) == pytest.approx(1.0, abs=0.01)
    assert cmd.clear_z is None
    assert cmd.grip_above_bottom == pytest.approx(top - 0.035 - 0.75, abs=0.006)
    # The arm reports success: the dispatcher now holds the object ...
    system.GetInputPort("arm_state").FixValue(context, ArmState(seq=1, kind="pick", result=ActionResult(Outcome.PICKED),
                                                                success=True))
    advance(simulator, 0.02)
    status = out(system, context, "status")
    assert status.seq == 1 and status.holding and not status.busy
    assert status.grip_above_bottom == pytest.approx(cmd.grip_above_bottom)
    assert status.history[-1] == (f"Step 1: pick([{', '.join(f'{v:g}' for v in box)}]) "
                                  "-> pick succeeded: holding the object")
    # ... refuses a second pick while it holds one ...
    system.GetInputPort("action").FixValue(context, agent_action(2, "pick", box_text(box)))
    advance(simulator, 0.02)
    status = out(system, context, "status")
    assert status.seq == 2 and status.outcome.text() == "pick failed: already holding an object" and status.holding
    assert out(system, context, "arm_command").seq == 1
    # ... and a place on the free table beside it goes to the surface point under the box,
    # with the grasp height from the pick.
    spot = ((0.75, -0.3, 0.75), (0.85, -0.2, 0.75))
    place_box = box_around(X_WC, *spot, margin=0)
    system.GetInputPort("action").FixValue(context, agent_action(3, "place", box_text(place_box)))
    advance(simulator, 0.02)
    place = out(system, context, "arm_command")
    assert place.seq == 3 and place.kind == "place"
    np.testing.assert_allclose(place.p_W, (0.8, -0.25, 0.75), atol=0.01)
    assert place.grip_above_bottom == pytest.approx(cmd.grip_above_bottom)
    # The released object ends the holding; the episode's final action is done.
    system.GetInputPort("arm_state").FixValue(context, ArmState(seq=3, kind="place", success=True,
                                                                result=ActionResult(Outcome.PLACED)))
    advance(simulator, 0.02)
    status = out(system, context, "status")
    assert status.seq == 3 and status.placed and not status.holding and not status.busy
    assert len(status.history) == 3


# -- EpisodeMonitor ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def monitor_world():
    """The Fetch and the target object (a free body) in a plant of their own, and the
    single-table episode (target on the kitchen table, goal the kitchen shelf)."""
    episode = single_table_episode()
    plant = MultibodyPlant(0.0)
    fetch = add_fetch(plant)
    o = episode.target_object
    body = plant.AddRigidBody("object_0", plant.AddModelInstance("objects"),
                              SpatialInertia.SolidCylinderWithMass(o.mass, o.size[0], o.height, [0, 0, 1]))
    plant.Finalize()
    return episode, plant, fetch, body


def make_monitor(monitor_world, kin, *, max_time=100.0, settle_time=1.0):
    episode, plant, fetch, body = monitor_world
    system = EpisodeMonitor(episode=episode, plant=plant, target_body=body, kinematics=kin, fetch_instance=fetch,
                            max_steps=10, max_time=max_time, repeats=3, no_progress=8, stop_on_dead_loop=True,
                            lenient_radius=1.7, world_state_size=plant.num_multibody_states(), period=0.1,
                            settle_time=settle_time)
    context = system.CreateDefaultContext()
    system.GetInputPort("status").FixValue(context, DispatchStatus())
    system.GetInputPort("action").FixValue(context, AgentAction())
    return system, context, Simulator(system, context)


def world_state(monitor_world, *, base, p_object=None, at_tool=False):
    """The plant's [q; v]: the Fetch in CARRY at `base`, the object at p_object (or in the
    tool, between the fingers)."""
    _, plant, fetch, body = monitor_world
    context = plant.CreateDefaultContext()
    q = robot_x(base=base)[:15]
    plant.SetPositions(context, fetch, q)
    if at_tool:
        p_object = FetchKinematics().X_WT(q).translation()
    plant.SetFreeBodyPose(context, body, RigidTransform(np.asarray(p_object, dtype=float)))
    return plant.GetPositionsAndVelocities(context)


def set_world(system, context, x):
    system.GetInputPort("world_state").FixValue(context, x)


HALF = 0.095 / 2  # the cylinder's half height


def test_monitor_flags_placed_and_success_when_the_object_rests_on_the_goal_shelf(monitor_world, kin):
    episode = monitor_world[0]
    shelf = episode.home.furniture_named(episode.goal_receptacle)
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(1.2, 2.5, math.pi),
                                           p_object=(shelf.x + 0.05, shelf.y, shelf.height + HALF)))
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=4, placed=True))
    system.GetInputPort("action").FixValue(context, AgentAction(seq=4))
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert f.placed and f.success_strict and f.success_lenient and not f.holding
    assert f.steps == 4 and not f.done
    assert dict(f.extra)["object_z"] == pytest.approx(shelf.height + HALF)
    simulator.AdvanceTo(1.15)  # settle_time after the place
    f = out(system, context, "flags")
    assert f.done and f.done_reason == "placed"


@pytest.mark.parametrize("where", ["floor beside the shelf", "above the shelf", "on the start table"])
def test_monitor_does_not_flag_placed_for_an_object_off_the_goal_surface(monitor_world, kin, where):
    episode = monitor_world[0]
    shelf = episode.home.furniture_named(episode.goal_receptacle)
    table = episode.home.furniture_named(episode.start_receptacle)
    p = {"floor beside the shelf": (shelf.x + 0.6, shelf.y, HALF),
         "above the shelf": (shelf.x, shelf.y, shelf.height + HALF + 0.1),
         "on the start table": (table.x - 0.3, table.y, table.height + HALF)}[where]
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(4.5, 1.0, 0.0), p_object=p))
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=4, placed=True))
    system.GetInputPort("action").FixValue(context, AgentAction(seq=4))
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert not f.placed and not f.success_strict
    # Released within 1.7 m of the shelf's surface: OWMM-Agent's lenient success.
    assert f.success_lenient == (where != "on the start table")


def test_monitor_flags_holding_and_at_goal_when_the_object_is_carried_to_the_goal(monitor_world, kin):
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(1.2, 2.5, math.pi), at_tool=True))
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=3, holding=True))
    system.GetInputPort("action").FixValue(context, AgentAction(seq=3))
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert f.holding and f.at_goal and f.at_object and not f.placed and not f.success_strict
    assert f.last_progress_step == 3
    # Sticky: the stages stay reached when the object is back on the table.
    episode = monitor_world[0]
    table = episode.home.furniture_named(episode.start_receptacle)
    set_world(system, context, world_state(monitor_world, base=(4.5, 1.0, 0.0),
                                           p_object=(table.x - 0.3, table.y, table.height + HALF)))
    advance(simulator, 0.1)
    f = out(system, context, "flags")
    assert f.holding and f.at_goal and f.at_object


def test_monitor_does_not_flag_at_goal_when_carrying_far_from_the_goal(monitor_world, kin):
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(2.17, 2.5, 0.0), at_tool=True))  # 1.67 m from the shelf
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert f.holding and f.at_object and not f.at_goal


def test_monitor_does_not_flag_at_goal_for_the_base_at_the_goal_without_the_object(monitor_world, kin):
    episode = monitor_world[0]
    table = episode.home.furniture_named(episode.start_receptacle)
    o = episode.target_object
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(1.2, 2.5, math.pi),
                                           p_object=(o.x, o.y, table.height + HALF)))
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert not f.holding and not f.at_goal and not f.at_object  # 1.52 m from the object


def test_monitor_ends_the_episode_when_the_time_budget_is_spent(monitor_world, kin):
    system, context, simulator = make_monitor(monitor_world, kin, max_time=0.3)
    set_world(system, context, world_state(monitor_world, base=(4.5, 1.0, 0.0), p_object=(2.72, 2.5, 0.75 + HALF)))
    simulator.AdvanceTo(0.25)
    assert not out(system, context, "flags").done
    simulator.AdvanceTo(0.35)
    f = out(system, context, "flags")
    assert f.done and f.done_reason == "time budget spent"


def test_monitor_flags_a_dead_loop_for_the_same_action_repeated(monitor_world, kin):
    system, context, simulator = make_monitor(monitor_world, kin)
    set_world(system, context, world_state(monitor_world, base=(4.5, 1.0, 0.0), p_object=(2.72, 2.5, 0.75 + HALF)))
    key = ("nav_to_point", None, (1.0, 2.0, 3.0, 4.0))
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=3, keys=(key,) * 3))
    system.GetInputPort("action").FixValue(context, AgentAction(seq=3))
    advance(simulator, 0.05)
    f = out(system, context, "flags")
    assert f.dead_loop and "nav_to_point" in f.dead_loop_reason and "3 times in a row" in f.dead_loop_reason
    assert f.done and f.done_reason == "dead loop"


# -- OwmmAgent -----------------------------------------------------------------------------
IMAGE_W, IMAGE_H = 8, 6
INSTRUCTION = "Move the red mug from the kitchen table to the kitchen shelf."


class _Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, observation, action):
        self.calls.append((observation, action))


def make_agent(kin, policy, *, max_steps=5, on_decision=None, x=None, ground_truth=True):
    """The agent with fixed inputs; `ground_truth=False` leaves label_image and world_state
    unconnected (evaluating them would raise)."""
    system = OwmmAgent(policy=policy, instruction=INSTRUCTION, pose_graph=PoseGraph(), kinematics=kin,
                       max_steps=max_steps, world_state_size=7, period=0.05, on_decision=on_decision)
    context = system.CreateDefaultContext()
    rgb = ImageRgba8U(IMAGE_W, IMAGE_H)
    rgb.mutable_data[:, :, :3] = 77
    system.GetInputPort("color_image").FixValue(context, rgb)
    system.GetInputPort("depth_image").FixValue(context, ImageDepth32F(IMAGE_W, IMAGE_H, 1.5))
    if ground_truth:
        system.GetInputPort("label_image").FixValue(context, ImageLabel16I(IMAGE_W, IMAGE_H, 3))
        system.GetInputPort("world_state").FixValue(context, np.arange(7.0))
    system.GetInputPort("robot_state").FixValue(context, robot_x() if x is None else x)
    system.GetInputPort("status").FixValue(context, DispatchStatus())
    return system, context, Simulator(system, context)


PICK_REPLY = json.dumps({"reasoning": "The mug is in view.", "action": "pick",
                         "action_information": "<box>[[100, 200, 300, 400]]</box>",
                         "summarization": "Picking the mug."})


def test_agent_publishes_the_parsed_action_of_a_replay_policy_reply(kin):
    system, context, simulator = make_agent(kin, ReplayPolicy([PICK_REPLY]))
    assert out(system, context, "action") == AgentAction()
    advance(simulator, 0.01)
    a = out(system, context, "action")
    assert a.seq == 1 and a.reply == PICK_REPLY and a.time == 0.0
    assert a.parsed == ParsedAction(action="pick", box=(100.0, 200.0, 300.0, 400.0),
                                    reasoning="The mug is in view.", summarization="Picking the mug.")


def test_agent_publishes_a_parse_error_for_a_reply_that_is_not_json(kin):
    system, context, simulator = make_agent(kin, ReplayPolicy(["I will pick up the red mug now."]))
    advance(simulator, 0.01)
    a = out(system, context, "action")
    assert a.seq == 1 and a.reply == "I will pick up the red mug now."
    assert isinstance(a.parsed, ParseError) and a.parsed.kind == "not_json"
    assert a.parsed.message.startswith("invalid reply (not_json)")


def test_agent_decides_again_only_after_the_dispatcher_reports_the_last_action(kin):
    search = json.dumps({"reasoning": "", "action": "search_scene_frame", "action_information": 2, "summarization": ""})
    system, context, simulator = make_agent(kin, ReplayPolicy([search, PICK_REPLY]))
    advance(simulator, 0.01)
    assert out(system, context, "action").seq == 1
    advance(simulator, 0.2)  # the dispatcher has not taken it yet
    assert out(system, context, "action").seq == 1
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=0, busy=True))
    advance(simulator, 0.2)
    assert out(system, context, "action").seq == 1
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=1, outcome="retrieved scene frame 2"))
    t = context.get_time()
    advance(simulator, 0.05)
    a = out(system, context, "action")
    assert a.seq == 2 and a.reply == PICK_REPLY and a.parsed.action == "pick"
    assert t <= a.time < t + 0.05 + 1e-9


def test_agent_stops_deciding_at_the_step_budget_and_after_a_place(kin):
    system, context, simulator = make_agent(kin, ReplayPolicy([PICK_REPLY] * 3), max_steps=1)
    advance(simulator, 0.01)
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=1))
    advance(simulator, 0.3)
    assert out(system, context, "action").seq == 1  # budget spent
    system, context, simulator = make_agent(kin, ReplayPolicy([PICK_REPLY] * 3))
    advance(simulator, 0.01)
    system.GetInputPort("status").FixValue(context, DispatchStatus(seq=1, placed=True))
    advance(simulator, 0.3)
    assert out(system, context, "action").seq == 1  # the episode's final action is done


def test_agent_gives_a_privileged_policy_the_ground_truth_of_its_inputs(kin):
    recorder = _Recorder()
    seen = []

    class Expert:
        def decide_privileged(self, obs):
            seen.append(obs)
            return PICK_REPLY

    x = robot_x(base=(1.0, 2.0, 0.3), head=(0.1, 0.7))
    system, context, simulator = make_agent(kin, Expert(), on_decision=recorder, x=x)
    frame = _scene_frame(1, np.eye(4), 2.5)
    system.GetInputPort("scene_frames").FixValue(context, PoseGraph(frames=[frame]))
    advance(simulator, 0.01)
    (obs,) = seen
    assert len(obs.pose_graph.frames) == 1 and np.all(obs.pose_graph.frame(1).depth == 2.5)
    assert obs.step == 1 and obs.instruction == INSTRUCTION and obs.status == DispatchStatus()
    assert obs.rgb.shape == (IMAGE_H, IMAGE_W, 3) and np.all(obs.rgb == 77)
    assert obs.depth.shape == (IMAGE_H, IMAGE_W) and np.all(obs.depth == 1.5)
    assert obs.label.shape == (IMAGE_H, IMAGE_W) and np.all(obs.label == 3)
    np.testing.assert_array_equal(obs.robot_q, x[:15])
    np.testing.assert_array_equal(obs.world_state, np.arange(7.0))
    np.testing.assert_allclose(obs.X_WC, FetchKinematics().X_WC(x[:15]).GetAsMatrix4())
    (call,) = recorder.calls
    assert call[0] is obs and call[1] == out(system, context, "action")


def test_agent_turns_a_policy_exception_into_an_invalid_reply(kin):
    class Broken:
        def decide(self, observation):
            raise RuntimeError("model server down")

    system, context, simulator = make_agent(kin, Broken())
    advance(simulator, 0.01)
    a = out(system, context, "action")
    assert a.seq == 1 and a.reply == "<policy error: RuntimeError: model server down>"
    assert isinstance(a.parsed, ParseError)
