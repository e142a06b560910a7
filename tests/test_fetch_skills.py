"""Each skill alone in a minimal scene (one table, one object), driven through the exported
command ports of the station: navigation, a contact-grasp pick, pick + place, a pick of nothing."""
from __future__ import annotations

import math

import pytest
from pydrake.systems.analysis import Simulator

from diagrams.fetch_home import FetchScenario, FetchStation
from systems.fetch_homes import single_table_episode
from systems.fetch_types import ArmCommand, NavCommand


def make(episode=None):
    ep = episode or single_table_episode()
    st = FetchStation(episode=ep, scenario=FetchScenario())
    sim = Simulator(st.diagram)
    ctx = sim.get_mutable_context()
    st.diagram.GetInputPort("nav_command").FixValue(ctx, NavCommand())
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand())
    sim.Initialize()
    return st, sim, ctx


def arm_state(st, ctx):
    return st.arm.GetOutputPort("state").Eval(st.arm.GetMyContextFromRoot(ctx))


def nav_state(st, ctx):
    return st.navigation.GetOutputPort("state").Eval(st.navigation.GetMyContextFromRoot(ctx))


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
    ok = run_until(sim, st, ctx, lambda: nav_state(st, ctx).result != "", 40.0)
    s = nav_state(st, ctx)
    assert ok and s.success, s.result
    q = st.robot_q(ctx)
    assert st.grid.is_free(q[:2])
    assert math.hypot(q[0] - target[0], q[1] - target[1]) < 1.0
    heading = math.atan2(target[1] - q[1], target[0] - q[0])
    assert abs((q[2] - heading + math.pi) % (2 * math.pi) - math.pi) < 0.15


def test_pick_lifts_the_object_with_a_contact_grasp():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=grasp_point(ep)))
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).result != "", 25.0)
    s = arm_state(st, ctx)
    assert ok and s.success, s.result
    p = st.object_pose(ctx, "object_0").translation()
    assert p[2] > 0.75 + 0.2  # carried well above the table
    q = st.robot_q(ctx)
    assert min(q[13], q[14]) > 0.003  # the fingers are held apart by the object


@pytest.mark.slow
def test_pick_then_place_puts_the_object_on_the_other_side_of_the_table():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=grasp_point(ep)))
    assert run_until(sim, st, ctx, lambda: arm_state(st, ctx).success, 25.0)
    h = grasp_point(ep)[2] - 0.75
    st.diagram.GetInputPort("arm_command").FixValue(
        ctx, ArmCommand(seq=2, kind="place", p_W=(2.75, 2.25, 0.75), grip_above_bottom=h))
    ok = run_until(sim, st, ctx, lambda: arm_state(st, ctx).seq == 2 and arm_state(st, ctx).result != "", 60.0)
    assert ok and arm_state(st, ctx).success, arm_state(st, ctx).result
    sim.AdvanceTo(ctx.get_time() + 1.0)
    p = st.object_pose(ctx, "object_0").translation()
    assert math.hypot(p[0] - 2.75, p[1] - 2.25) < 0.03
    assert abs(p[2] - (0.75 + 0.095 / 2)) < 0.01  # standing on the table


@pytest.mark.slow
def test_pick_at_an_empty_spot_reports_that_the_gripper_closed_on_nothing():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(2.72, 2.2, 0.80)))
    assert run_until(sim, st, ctx, lambda: arm_state(st, ctx).result != "", 25.0)
    s = arm_state(st, ctx)
    assert not s.success and "nothing" in s.result


def test_pick_out_of_reach_fails_without_moving():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(3.3, 2.5, 0.8)))
    sim.AdvanceTo(0.2)
    s = arm_state(st, ctx)
    assert not s.success and "reach" in s.result


def test_place_with_an_empty_gripper_reports_the_drop():
    ep = single_table_episode()
    st, sim, ctx = make(ep)
    # Close the (empty) fingers with a pick at an empty spot, then ask for a place.
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=1, kind="pick", p_W=(2.72, 2.2, 0.80)))
    in_lift = lambda: arm_state(st, ctx).active and arm_state(st, ctx).plan[arm_state(st, ctx).index].name == "lift"
    assert run_until(sim, st, ctx, in_lift, 20.0)
    st.diagram.GetInputPort("arm_command").FixValue(ctx, ArmCommand(seq=2, kind="place", p_W=(2.75, 2.25, 0.75)))
    sim.AdvanceTo(ctx.get_time() + 0.1)
    s = arm_state(st, ctx)
    assert s.seq == 2 and not s.success and "empty" in s.result
