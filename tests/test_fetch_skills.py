"""Each skill alone in a minimal scene (one table, one object), driven through the exported
command ports of the top-level diagram built without an agent: navigation, a contact-grasp
pick, pick + place, a pick of nothing. Results are read from its exported output ports."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from diagrams.fetch.pipeline import build_fetch_pipeline
from models.fetch.robot import FINGERS
from scenarios.fetch.homes import single_table_episode
from scenarios.fetch.schema import FetchScenario
from skills.fetch.types import ArmCommand, NavCommand
from vlm.fetch.actions import Outcome


def make(episode=None):
    ep = episode or single_table_episode()
    st = build_fetch_pipeline(episode=ep, scenario=FetchScenario())
    sim = Simulator(st.diagram)
    ctx = sim.get_mutable_context()
    st.diagram.GetInputPort("nav_command").FixValue(ctx, NavCommand())
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand())
    sim.Initialize()
    return st, sim, ctx


def arm_state(st, ctx):
    return st.diagram.GetOutputPort("arm_state").Eval(ctx)


def nav_state(st, ctx):
    return st.diagram.GetOutputPort("nav_state").Eval(ctx)


def robot_q(st, ctx) -> np.ndarray:
    return np.asarray(st.diagram.GetOutputPort("fetch_state").Eval(ctx))[:st.station.fetch_nq]


def object_pose(st, ctx, body: str):
    return st.diagram.GetOutputPort("body_poses").Eval(ctx)[int(st.station.object_bodies[body].index())]


def finger_gaps(st, q) -> list[float]:
    return [float(q[st.kinematics.q_index[n]]) for n in FINGERS]


def run_until(sim, st, ctx, done, t_max):
    while ctx.get_time() < t_max:
        sim.AdvanceTo(ctx.get_time() + 0.5)
        if done():
            return True
    return False


def grasp_point(ep):
    o = ep.target_object
    return (o.x, o.y, ep.home.furniture_named(o.receptacle).height + o.height - 0.035)


def test_navigation_plans_around_the_table_and_stops_facing_the_point():
    ep = single_table_episode(start_pose=(1.0, 1.0, 0.0))
    st, sim, ctx = make(ep)
    target = (3.5, 2.5, 0.75)  # the far side of the table
    st.diagram.GetInputPort("nav_command").FixValue(ctx, NavCommand(seq=1, p_W=target))
    ok = run_until(sim, st, ctx, lambda: nav_state(st, ctx).result is not None, 40.0)
    s = nav_state(st, ctx)
    assert ok and s.success, s.result
    q = robot_q(st, ctx)
    assert st.grid.is_free(q[:2])
    assert math.hypot(q[0] - target[0], q[1] - target[1]) < 1.0
    heading = math.atan2(target[1] - q[1], target[0] - q[0])
    assert abs((q[2] - heading + math.pi) % (2 * math.pi) - math.pi) < 0.15


def test_pick_lifts_the_object_with_a_contact_grasp():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=grasp_point(ep)))
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).result is not None, 25.0)
    s = arm_state(st, ctx)
    assert ok and s.success, s.result
    p = object_pose(st, ctx, "object_0").translation()
    assert p[2] > 0.75 + 0.2  # carried well above the table
    q = robot_q(st, ctx)
    assert min(finger_gaps(st, q)) > 0.003  # the fingers are held apart by the object


@pytest.mark.slow
def test_pick_then_place_puts_the_object_on_the_other_side_of_the_table():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=grasp_point(ep)))
    assert run_until(sim, st, ctx, lambda: arm_state(st, ctx).success, 25.0)
    h = grasp_point(ep)[2] - 0.75
    st.diagram.GetInputPort("arm_command").FixValue(
        ctx, ArmCommand(seq=2, kind="place", p_W=(2.75, 2.25, 0.75), grip_above_bottom=h))
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).seq == 2 and arm_state(st, ctx).result is not None, 60.0)
    assert ok and arm_state(st, ctx).success, arm_state(st, ctx).result
    sim.AdvanceTo(ctx.get_time() + 1.0)
    p = object_pose(st, ctx, "object_0").translation()
    assert math.hypot(p[0] - 2.75, p[1] - 2.25) < 0.03
    assert abs(p[2] - (0.75 + 0.095 / 2)) < 0.01  # standing on the table


@pytest.mark.slow
def test_pick_at_an_empty_spot_reports_that_the_gripper_closed_on_nothing():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(2.72, 2.2, 0.80)))
    assert run_until(sim, st, ctx, lambda: arm_state(st, ctx).result is not None, 25.0)
    s = arm_state(st, ctx)
    assert not s.success and s.result.outcome is Outcome.CLOSED_ON_NOTHING


def test_pick_out_of_reach_fails_without_moving():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(3.3, 2.5, 0.8)))
    sim.AdvanceTo(0.2)
    s = arm_state(st, ctx)
    assert not s.success and s.result.outcome is Outcome.OUT_OF_REACH


def test_place_with_an_empty_gripper_reports_the_drop():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    # Close the (empty) fingers with a pick at an empty spot, then ask for a place.
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(2.72, 2.2, 0.80)))
    def in_lift():
        return arm_state(st, ctx).active and arm_state(st, ctx).plan[arm_state(st, ctx).index].name == "lift"

    assert run_until(sim, st, ctx, in_lift, 20.0)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=2, kind="place", p_W=(2.75, 2.25, 0.75)))
    sim.AdvanceTo(ctx.get_time() + 0.1)
    s = arm_state(st, ctx)
    assert s.seq == 2 and not s.success and s.result.outcome is Outcome.GRIPPER_EMPTY


# -- perception-driven picks (seeds 900052 and 900073) ------------------------------
def perceive_pick(st, ctx, body="object_0", *, yaw_from_perception=True):
    """The dispatcher's pick path: box of the object's visible pixels in the head view
    (as the expert draws it) + head depth -> estimate_grasp -> ArmCommand."""
    from skills.fetch.expert import label_box
    from skills.fetch.geometry import estimate_grasp
    from vlm.fetch.owmm_schema import pixels_to_box

    depth = np.array(st.diagram.GetOutputPort("head_camera_depth_image").Eval(ctx).data)[:, :, 0]
    label = np.array(st.diagram.GetOutputPort("head_camera_label_image").Eval(ctx).data)[:, :, 0]
    (u1, v1, u2, v2), n = label_box(label, int(st.station.object_bodies[body].index()))
    assert n > 100, "the object is not in the head view"
    K = st.station.intrinsics
    q = robot_q(st, ctx)
    g = estimate_grasp(K, st.kinematics.X_WC(q).GetAsMatrix4(), depth, pixels_to_box(u1, v1, u2, v2, K.width, K.height),
                       base_yaw=float(q[2]), robot_xy=(float(q[0]), float(q[1])))
    assert g is not None
    return g, ArmCommand(seq=1, kind="pick", p_W=g.p_WG, yaw=g.yaw if yaw_from_perception else None, clear_z=g.clear_z,
                         grip_above_bottom=g.p_WG[2] - g.surface_z)


def look_at_object(st, sim, ctx, ep):
    """A nav command to the object's own point: the base stays (it stands at the nearest free
    spot already) and the head turns to look at it, as before every pick of the expert."""
    o = ep.target_object
    p = (o.x, o.y, ep.home.furniture_named(o.receptacle).height + o.height / 2)
    st.diagram.GetInputPort("nav_command").FixValue(ctx, NavCommand(seq=1, p_W=p))
    assert run_until(sim, st, ctx, lambda: nav_state(st, ctx).result is not None, 20.0)
    assert nav_state(st, ctx).success, nav_state(st, ctx).result


# 0.85: 49 degrees from the base's yaw, the default grasp would close on the corners (seed
# 900052's block was 12 degrees off); -1.3: the wrist roll runs out of range turning that way,
# the arm takes the same grasp turned by pi (seed 900101).
@pytest.mark.parametrize("yaw_obj", [0.85, -1.3])
def test_pick_of_a_turned_box_closes_the_fingers_across_its_short_side(yaw_obj):
    from dataclasses import replace

    ep = single_table_episode(object_shape="box")
    ep = replace(ep, objects=(replace(ep.objects[0], yaw=yaw_obj),))
    st, sim, ctx = make(ep)
    look_at_object(st, sim, ctx, ep)
    g, cmd = perceive_pick(st, ctx)
    assert g.top_shape == "rectangle" and abs(g.width - 0.045) < 0.006
    st.diagram.GetInputPort("arm_command").FixValue(ctx, cmd)
    def in_lift():
        return arm_state(st, ctx).active and arm_state(st, ctx).plan[arm_state(st, ctx).index].name == "lift"

    assert run_until(sim, st, ctx, in_lift, ctx.get_time() + 20.0)
    # Closed on the two long faces: the tool's closing axis is along the box's short side
    # (its local y) and the box did not turn in the fingers.
    X_WO = object_pose(st, ctx, "object_0")
    q = robot_q(st, ctx)
    c_W = st.kinematics.X_WT(q).rotation().matrix()[:, 1]
    short_W = X_WO.rotation().matrix()[:, 1]
    assert abs(c_W @ short_W) > math.cos(math.radians(8))
    assert abs(math.remainder(X_WO.rotation().ToRollPitchYaw().yaw_angle() - yaw_obj, math.pi / 2)) < 0.08
    assert min(finger_gaps(st, q)) > 0.015  # 45 mm between the pads
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).result is not None, ctx.get_time() + 20.0)
    assert ok and arm_state(st, ctx).success, arm_state(st, ctx).result
    assert object_pose(st, ctx, "object_0").translation()[2] > 0.75 + 0.2


def _bed_beside_sphere_episode():
    """Seed 900073's pick in a one-room scene: a peach on a bed, 0.125 m from the 0.9 m high
    headboard on the arm's (right) side; the robot stands in front of it."""
    from scenarios.fetch.homes import Episode, Furniture, Home, PlacedObject, Room

    room = Room(name="bedroom", bounds=(0.05, 0.05, 5.95, 4.95), floor_color=(0.8, 0.78, 0.7))
    # Front (+x_F) faces -y; the headboard (+y_F end) is at x = bx + 0.985. (bx, by) put the
    # bed on the occupancy grid so that the robot stands straight in front of the peach, as
    # in the episode.
    bx, by = 3.02, 3.02
    bed = Furniture(name="bed", kind="bed", room="bedroom", x=bx, y=by, yaw=-math.pi / 2,
                    depth=1.41, width=2.05, height=0.556, color=(0.6, 0.6, 0.8))
    desk = Furniture(name="desk", kind="desk", room="bedroom", x=1.0, y=1.0, yaw=0.0,
                     depth=0.6, width=1.2, height=0.75, color=(0.5, 0.35, 0.2))
    home = Home(seed=0, rooms=(room,), furniture=(bed, desk), bounds=(-0.05, -0.05, 6.05, 5.05),
                walls=((3.0, 0.0, 6.1, 0.1), (3.0, 5.0, 6.1, 0.1), (0.0, 2.5, 0.1, 5.1), (6.0, 2.5, 0.1, 5.1)))
    hx = bx + 2.05 / 2 - 0.08  # the headboard's inner face
    peach = PlacedObject(body="object_0", name="white peach", category="peach", shape="sphere", size=(0.037,),
                         mass=0.15, rgb=(0.95, 0.95, 0.95), receptacle="bed", x=hx - 0.125, y=by - 1.41 / 2 + 0.08,
                         yaw=-0.57)
    return Episode(seed=0, home=home, objects=(peach,), target="object_0", start_receptacle="bed",
                   goal_receptacle="desk", instruction="Please carry the white peach from the bed to the desk.",
                   start_pose=(peach.x + 0.03, peach.y - 0.52, math.pi / 2 - 0.05))


def test_pick_of_a_sphere_beside_a_headboard_swings_in_above_it_and_holds_it_at_the_equator():
    ep = _bed_beside_sphere_episode()
    st, sim, ctx = make(ep)
    look_at_object(st, sim, ctx, ep)
    g, cmd = perceive_pick(st, ctx)
    assert g.sphere and abs(g.p_WG[2] - (0.556 + 0.037)) < 0.01
    assert g.clear_z is not None and abs(g.clear_z - 0.9) < 0.02  # the headboard's top
    st.diagram.GetInputPort("arm_command").FixValue(ctx, cmd)
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).result is not None, ctx.get_time() + 30.0)
    s = arm_state(st, ctx)
    assert ok and s.success, s.result
    assert object_pose(st, ctx, "object_0").translation()[2] > 0.9  # carried over the headboard


def test_the_approach_is_raised_over_an_obstacle_only_when_it_can_be_cleared():
    from skills.fetch.arm import ArmParams, pre_height

    p = ArmParams()
    assert pre_height(p, 0.60, None, 0.019) == pytest.approx(0.72)  # nominal: 0.12 over the target
    assert pre_height(p, 0.60, 0.61, 0.019) == pytest.approx(0.72)  # a low neighbour: nominal
    assert pre_height(p, 0.60, 0.90, 0.019) == pytest.approx(0.90 + 0.08 + 0.019)  # a headboard
    assert pre_height(p, 0.60, 1.80, 0.019) == pytest.approx(0.72)  # a wall: cannot be cleared
