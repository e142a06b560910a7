"""Unit tests of the Fetch's skill-level systems (gravity compensation and command mux, small
Diagrams of Drake primitives; navigation and arm, LeafSystems), one system at a time: each is
built alone (no station), its inputs are fixed, its outputs evaluated, and its events run by
a short Simulator on the system alone.

After `Simulator.AdvanceTo(t)` the periodic updates at 0, h, ..., < t have run (an update at
exactly t runs at the start of the next advance).
"""

import math
from itertools import pairwise

import numpy as np
import pytest
from fetch_system_fixtures import (
    HEAD_DRIVING,
    Q8_BENT,
    advance,
    angle_between,
    out,
    robot_x,
)
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from common.angles import wrap_angle
from models.fetch.robot import (
    ARM8,
    CARRY,
    FINGER_OPEN,
    JOINTS,
    make_control_plant,
    tool_rotation,
)
from scenarios.fetch.homes import OccupancyGrid, single_table_episode
from skills.fetch.arm import ArmParams
from skills.fetch.geometry import head_look_at
from skills.fetch.navigation import GridPlanner, NavParams
from skills.fetch.types import (
    ArmCommand,
    NavCommand,
)
from systems.fetch.arm import FetchArm
from systems.fetch.command_mux import FetchCommandMux
from systems.fetch.gravity_compensation import FetchGravityCompensation
from systems.fetch.navigation import FetchNavigation


# -- gravity_compensation ------------------------------------------------------------------
def test_gravity_compensation_is_minus_the_gravity_forces_of_each_actuated_joint(control_plant):
    system = FetchGravityCompensation(plant=control_plant)
    context = system.CreateDefaultContext()
    x = robot_x(base=(1.0, -2.0, 0.7), q8=Q8_BENT, head=(0.3, 0.6), fingers=(0.03, 0.03))
    system.GetInputPort("robot_state").FixValue(context, x)
    u = out(system, context, "actuation")
    ref = make_control_plant()
    ref_context = ref.CreateDefaultContext()
    ref.SetPositions(ref_context, x[:15])
    tau_g = ref.CalcGravityGeneralizedForces(ref_context)
    assert len(u) == ref.num_actuated_dofs() == 15
    for a in ref.GetJointActuatorIndices():
        actuator = ref.get_joint_actuator(a)
        assert u[actuator.input_start()] == pytest.approx(-tau_g[actuator.joint().velocity_start()], abs=1e-9)
    assert np.max(np.abs(u)) > 1.0  # the bent arm carries real load


def test_gravity_compensation_holds_the_robot_still_at_rest(control_plant):
    system = FetchGravityCompensation(plant=control_plant)
    context = system.CreateDefaultContext()
    x = robot_x(q8=Q8_BENT, head=(-0.4, 0.8))
    system.GetInputPort("robot_state").FixValue(context, x)
    u = out(system, context, "actuation")
    # The same robot, continuous and without PD: with u as its actuation, nothing accelerates.
    ref = make_control_plant()
    ref_context = ref.CreateDefaultContext()
    ref.SetPositionsAndVelocities(ref_context, x)
    ref.get_actuation_input_port().FixValue(ref_context, u)
    derivatives = ref.AllocateTimeDerivatives()
    ref.CalcTimeDerivatives(ref_context, derivatives)
    vdot = derivatives.get_vector().CopyToVector()[15:]
    np.testing.assert_allclose(vdot, 0.0, atol=1e-8)


def test_gravity_compensation_is_zero_on_unloaded_joints_and_the_weight_above_the_torso_lift(control_plant):
    system = FetchGravityCompensation(plant=control_plant)
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, robot_x(base=(0.5, 0.5, 1.0), q8=Q8_BENT, head=(0.7, 0.5)))
    u = out(system, context, "actuation")
    # Horizontal prismatic base joints and joints about vertical axes carry no gravity load.
    for name in ("base_x_joint", "base_y_joint", "base_yaw_joint", "head_pan_joint"):
        assert u[JOINTS.index(name)] == pytest.approx(0.0, abs=1e-9), name
    # The vertical torso lift holds up everything above it.
    torso = control_plant.GetJointByName("torso_lift_joint")
    above = control_plant.GetBodiesKinematicallyAffectedBy([torso.index()])
    mass = sum(control_plant.get_body(b).default_mass() for b in above)
    g = -control_plant.gravity_field().gravity_vector()[2]
    assert mass > 10.0
    assert u[JOINTS.index("torso_lift_joint")] == pytest.approx(mass * g, rel=1e-9)


# -- command_mux ---------------------------------------------------------------------------
def test_command_mux_places_each_part_at_the_plants_joint_indices_of_the_desired_state(control_plant):
    mux = FetchCommandMux()
    context = mux.CreateDefaultContext()
    base, head = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [7.0, 8.0]
    arm, grip = [11.0 + k for k in range(8)], [21.0, 22.0]
    mux.GetInputPort("base_desired").FixValue(context, base)
    mux.GetInputPort("head_desired").FixValue(context, head)
    mux.GetInputPort("arm_desired").FixValue(context, arm)
    mux.GetInputPort("gripper_desired").FixValue(context, grip)
    x_d = out(mux, context, "desired_state")
    q_want = dict(zip(("base_x_joint", "base_y_joint", "base_yaw_joint"), base[:3]))
    q_want.update(zip(("head_pan_joint", "head_tilt_joint"), head))
    q_want.update(zip(ARM8, arm))
    q_want.update(zip(("r_gripper_finger_joint", "l_gripper_finger_joint"), grip))
    v_want = dict(zip(("base_x_joint", "base_y_joint", "base_yaw_joint"), base[3:]))
    n = control_plant.num_positions()
    assert len(x_d) == 2 * n == control_plant.get_desired_state_input_port(
        control_plant.GetJointByName("base_x_joint").model_instance()).size()
    # By the joints' position / velocity indices ...
    for name, value in q_want.items():
        joint = control_plant.GetJointByName(name)
        assert x_d[joint.position_start()] == value, name
        assert x_d[n + joint.velocity_start()] == v_want.get(name, 0.0), name
    # ... and by actuator, which is how the plant's PD reads its desired-state input.
    for k, a in enumerate(control_plant.GetJointActuatorIndices()):
        name = control_plant.get_joint_actuator(a).joint().name()
        assert x_d[k] == q_want[name] and x_d[n + k] == v_want.get(name, 0.0), name


# -- FetchNavigation -----------------------------------------------------------------------
START = (1.0, 1.0, 0.0)
FAR_SIDE = (3.5, 2.5, 0.75)  # the far side of the table


@pytest.fixture(scope="module")
def nav_world():
    episode = single_table_episode(start_pose=START)
    params = NavParams()
    planner = GridPlanner(grid=OccupancyGrid(home=episode.home), res=params.plan_res,
                          wall_clearance=params.wall_clearance, wall_penalty=params.wall_penalty,
                          goal_wall_clearance=params.goal_wall_clearance, goal_slack=params.goal_slack)
    return planner, params


def make_navigation(nav_world, kin, *, initial_pose=START, measured=START):
    planner, params = nav_world
    system = FetchNavigation(planner=planner, params=params, initial_pose=initial_pose, robot_q_index=kin.q_index)
    context = system.CreateDefaultContext()
    system.GetInputPort("command").FixValue(context, NavCommand())
    system.GetInputPort("robot_state").FixValue(context, robot_x(base=measured))
    return system, context, Simulator(system, context)


def _distance_to_polyline(p, pts):
    best = math.inf
    for a, b in pairwise(pts):
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def _remaining_length(p, pts):
    """Path length from p (on the polyline) to its end."""
    best, remaining = None, None
    for k, (a, b) in enumerate(pairwise(pts)):
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        d = float(np.linalg.norm(p - (a + t * ab)))
        if best is None or d < best - 1e-9:
            rest = sum(float(np.linalg.norm(v - u)) for u, v in pairwise(pts[k + 1:]))
            best, remaining = d, (1 - t) * float(np.linalg.norm(ab)) + rest
    return remaining


def test_navigation_outputs_the_start_pose_and_driving_head_before_any_command(nav_world, kin):
    system, context, simulator = make_navigation(nav_world, kin)
    np.testing.assert_array_equal(out(system, context, "base_desired"), [*START, 0, 0, 0])
    np.testing.assert_array_equal(out(system, context, "head_desired"), HEAD_DRIVING)
    advance(simulator, 0.5)  # seq 0 is no command
    np.testing.assert_array_equal(out(system, context, "base_desired"), [*START, 0, 0, 0])
    s = out(system, context, "state")
    assert not s.active and s.seq == 0 and s.result is None and s.segments == ()


def test_navigation_moves_along_the_planned_path_and_ends_facing_the_point(nav_world, kin):
    planner, params = nav_world
    system, context, simulator = make_navigation(nav_world, kin)
    system.GetInputPort("command").FixValue(context, NavCommand(seq=1, p_W=FAR_SIDE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.seq == 1 and s.active and s.result is None
    pts = planner.plan(np.array(START[:2]), FAR_SIDE, max_goal_distance=params.max_goal_distance)
    assert len(pts) >= 3  # the table is in the way: not a straight line
    end = s.segments[-1].end
    np.testing.assert_allclose(end[:2], pts[-1], atol=1e-9)
    assert planner.grid.is_free(end[:2])
    heading = math.atan2(FAR_SIDE[1] - end[1], FAR_SIDE[0] - end[0])
    assert abs(wrap_angle(end[2] - heading)) < 1e-9
    # Sampled along the plan, the desired base lies on the planned path and gets ever closer
    # (along the path) to its end.
    t0, t1 = s.segments[0].t0, s.segments[-1].t1
    probe = context.Clone()
    remaining, moving = [], 0
    for t in np.linspace(t0, t1, 200):
        probe.SetTime(t)
        b = out(system, probe, "base_desired")
        assert _distance_to_polyline(b[:2], pts) < 1e-6, t
        remaining.append(_remaining_length(b[:2], pts))
        moving += np.linalg.norm(b[3:5]) > 0.05
    assert all(r1 <= r0 + 1e-9 for r0, r1 in pairwise(remaining))
    assert remaining[0] == pytest.approx(sum(np.linalg.norm(b - a) for a, b in pairwise(pts)))
    assert moving > 50
    probe.SetTime(t1 + 1.0)
    np.testing.assert_allclose(out(system, probe, "base_desired"), [*end, 0, 0, 0], atol=1e-12)
    # The head drives looking ahead and turns to the point during the final turn.
    probe.SetTime(0.5 * (t0 + s.segments[-1].t0))
    np.testing.assert_allclose(out(system, probe, "head_desired"), HEAD_DRIVING)
    probe.SetTime(t1)
    torso = CARRY[0]
    np.testing.assert_allclose(out(system, probe, "head_desired"), head_look_at(end, end[2], torso, FAR_SIDE))


def test_navigation_succeeds_when_the_base_and_head_reach_the_plan(nav_world, kin):
    system, context, simulator = make_navigation(nav_world, kin)
    system.GetInputPort("command").FixValue(context, NavCommand(seq=1, p_W=FAR_SIDE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    end = s.segments[-1].end
    system.GetInputPort("robot_state").FixValue(context, robot_x(base=end, head=s.head_final))
    simulator.AdvanceTo(s.segments[-1].t1 + 0.1)
    s = out(system, context, "state")
    assert s.success and not s.active
    assert s.result.text() == f"navigation succeeded: base at ({end[0]:.2f}, {end[1]:.2f}) facing the point"


def test_navigation_fails_when_the_base_does_not_follow_the_plan(nav_world, kin):
    system, context, simulator = make_navigation(nav_world, kin)  # the measured base stays at START
    system.GetInputPort("command").FixValue(context, NavCommand(seq=1, p_W=FAR_SIDE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    end, t1 = s.segments[-1].end, s.segments[-1].t1
    simulator.AdvanceTo(t1 + 0.5)
    assert out(system, context, "state").active  # still settling
    simulator.AdvanceTo(t1 + nav_world[1].settle_timeout + 0.1)
    s = out(system, context, "state")
    assert not s.active and not s.success
    gap = math.hypot(end[0] - START[0], end[1] - START[1])
    assert s.result.text() == f"navigation failed: base stopped {gap:.2f} m from the planned spot"


def test_navigation_to_an_unreachable_point_fails_and_holds_the_measured_base(nav_world, kin):
    measured = (1.2, 0.9, 0.3)
    system, context, simulator = make_navigation(nav_world, kin, measured=measured)
    system.GetInputPort("command").FixValue(context, NavCommand(seq=1, p_W=(20.0, 20.0, 0.0)))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.seq == 1 and not s.active and not s.success
    assert s.result.text() == "navigation failed: no reachable free spot near the point"
    np.testing.assert_allclose(out(system, context, "base_desired"), [*measured, 0, 0, 0])


# -- FetchArm ------------------------------------------------------------------------------
REACHABLE = (0.6, 0.0, 0.8)  # in front of a robot at the origin, table height


def make_arm(kin, *, x=None):
    x = robot_x() if x is None else x
    system = FetchArm(kinematics=kin, params=ArmParams())
    context = system.CreateDefaultContext()
    system.GetInputPort("command").FixValue(context, ArmCommand())
    system.GetInputPort("robot_state").FixValue(context, x)
    system.GetInputPort("ik_positions").FixValue(context, x[:15])
    return system, context, Simulator(system, context)


def test_arm_holds_its_initial_posture_with_open_fingers_before_any_command(kin):
    system, context, simulator = make_arm(kin)
    advance(simulator, 0.1)
    np.testing.assert_allclose(out(system, context, "arm_desired"), CARRY)
    np.testing.assert_allclose(out(system, context, "gripper_desired"), [FINGER_OPEN, FINGER_OPEN])
    assert out(system, context, "use_robot_state") is True
    s = out(system, context, "state")
    assert not s.active and s.seq == 0 and s.result is None


def test_arm_starts_a_pick_plan_on_a_new_command_with_the_pre_grasp_above_the_point(kin):
    system, context, simulator = make_arm(kin)
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="pick", p_W=REACHABLE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.seq == 1 and s.kind == "pick" and s.active and s.result is None and s.index == 0
    assert [ph.name for ph in s.plan] == ["raise", "pre-grasp", "descend", "close", "lift", "check", "carry"]
    assert s.yaw == pytest.approx(0.0)  # no grasp yaw: the base's
    p = ArmParams()
    by_name = {ph.name: ph for ph in s.plan}
    np.testing.assert_allclose(by_name["descend"].p_to, REACHABLE)
    np.testing.assert_allclose(by_name["lift"].p_to, np.add(REACHABLE, (0, 0, p.lift_height)))
    assert by_name["close"].gripper == 0.0 and by_name["descend"].gripper == FINGER_OPEN
    # The pre-grasp posture puts the tool approach_height above the point, pointing down.
    q = robot_x()[:15].copy()
    q[[JOINTS.index(n) for n in ARM8]] = by_name["pre-grasp"].q_to
    X_WT = kin.X_WT(q)
    np.testing.assert_allclose(X_WT.translation(), np.add(REACHABLE, (0, 0, p.approach_height)), atol=0.005)
    assert angle_between(X_WT.rotation(), tool_rotation(s.yaw)) < 0.03 + 1e-6  # the IK tolerance
    # The first phase starts from the held posture (joint space), the integrator follows the robot.
    np.testing.assert_allclose(out(system, context, "arm_desired"), CARRY, atol=1e-12)
    assert out(system, context, "use_robot_state") is True


def test_arm_turns_the_tool_to_the_commanded_grasp_yaw_equivalent_nearest_the_base(kin):
    system, context, simulator = make_arm(kin)
    # A two-finger grasp at yaw 3.0 is the same as at 3.0 - pi, which is nearer the base's 0.
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="pick", p_W=REACHABLE, yaw=3.0))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.active and s.yaw == pytest.approx(3.0 - math.pi)
    q = robot_x()[:15].copy()
    q[[JOINTS.index(n) for n in ARM8]] = s.plan[1].q_to  # pre-grasp
    assert angle_between(kin.X_WT(q).rotation(), tool_rotation(3.0 - math.pi)) < 0.03 + 1e-6


def test_arm_plans_a_place_that_releases_the_held_object_just_above_the_surface(kin):
    system, context, simulator = make_arm(kin, x=robot_x(fingers=(0.02, 0.02)))  # something held
    grip = 0.06
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="place", p_W=REACHABLE,
                                                                grip_above_bottom=grip))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.active and s.kind == "place" and s.result is None
    assert [ph.name for ph in s.plan] == ["raise", "pre-place", "lower", "open", "retreat", "stow"]
    release = np.add(REACHABLE, (0, 0, grip + ArmParams().release_clearance))
    by_name = {ph.name: ph for ph in s.plan}
    np.testing.assert_allclose(by_name["lower"].p_to, release)
    assert by_name["lower"].gripper == 0.0 and by_name["open"].gripper == FINGER_OPEN
    np.testing.assert_allclose(out(system, context, "gripper_desired"), [0.0, 0.0])  # keeps holding


def test_arm_rejects_a_point_out_of_reach_with_a_failure_text(kin):
    system, context, simulator = make_arm(kin)
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="pick", p_W=(1.5, 0.0, 0.9)))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert s.seq == 1 and not s.active and not s.success
    assert s.result.text() == "pick failed: the point (1.50, 0.00, 0.90) is out of the arm's reach"
    np.testing.assert_allclose(out(system, context, "arm_desired"), CARRY)


def test_arm_refuses_a_place_with_an_empty_gripper(kin):
    system, context, simulator = make_arm(kin, x=robot_x(fingers=(0.0, 0.0)))
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="place", p_W=REACHABLE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert not s.active and not s.success
    assert s.result.text() == "place failed: the gripper is empty (the object was dropped)"


def test_arm_reports_an_unknown_command_kind(kin):
    system, context, simulator = make_arm(kin)
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="wave", p_W=REACHABLE))
    advance(simulator, 0.01)
    s = out(system, context, "state")
    assert not s.active and s.result.text() == "arm: unknown command 'wave'"


def _run_pick(kin, finger_gap):
    """A whole pick with the measured robot frozen (fingers at `finger_gap`); returns the final
    state and what the outputs were at each sample (phase, use_robot_state, X_WE, gripper)."""
    x = robot_x(fingers=(finger_gap, finger_gap))
    system, context, simulator = make_arm(kin, x=x)
    system.GetInputPort("command").FixValue(context, ArmCommand(seq=1, kind="pick", p_W=REACHABLE))
    samples = []
    while context.get_time() < 40.0:
        advance(simulator, 0.1)
        s = out(system, context, "state")
        if not s.active:
            break
        # (Copies: Eval of an abstract port returns the cache entry, which the next Eval reuses.)
        samples.append((s.plan[s.index].name, bool(out(system, context, "use_robot_state")),
                        RigidTransform(out(system, context, "X_WE_desired")),
                        float(out(system, context, "gripper_desired")[0]), s))
    return system, context, s, samples


def test_pick_descends_in_a_straight_line_closes_and_succeeds_with_something_between_the_fingers(kin):
    system, context, s, samples = _run_pick(kin, 0.02)
    assert s.success and s.result.text() == "pick succeeded: holding the object"
    assert s.index == len(s.plan)
    names = [n for n, *_ in samples]
    assert [n for k, n in enumerate(names) if k == 0 or n != names[k - 1]] == [
        "raise", "pre-grasp", "descend", "close", "lift", "check", "carry"]
    p_tool = kin.X_WT(robot_x()[:15]).translation()  # where the (frozen) tool is
    for name, use_robot, X_WE, gripper, st in samples:
        assert use_robot is (name in ("raise", "pre-grasp", "carry")), name
        if name == "descend":
            # On the line from the measured tool to the grasp point, pointing down.
            p = X_WE.translation()
            d = np.subtract(REACHABLE, p_tool)
            along = np.dot(p - p_tool, d) / np.dot(d, d)
            assert -1e-9 <= along <= 1 + 1e-9
            np.testing.assert_allclose(p, p_tool + along * d, atol=1e-9)
            assert angle_between(X_WE.rotation(), tool_rotation(st.yaw)) < 1e-9
            assert gripper == FINGER_OPEN
        if name == "close":
            np.testing.assert_allclose(X_WE.translation(), REACHABLE)
    assert samples[-1][3] == 0.0  # carried closed
    np.testing.assert_allclose(out(system, context, "gripper_desired"), [0.0, 0.0])


def test_pick_that_closes_on_nothing_fails_at_the_check_and_stows_open(kin):
    system, context, s, _ = _run_pick(kin, 0.0)
    assert not s.success and not s.active
    assert s.result.text() == "pick failed: the gripper closed on nothing"
    assert s.plan[-1].name == "stow" and s.plan[-1].q_to == CARRY
    np.testing.assert_allclose(out(system, context, "gripper_desired"), [FINGER_OPEN, FINGER_OPEN])
    np.testing.assert_allclose(out(system, context, "arm_desired"), CARRY)


