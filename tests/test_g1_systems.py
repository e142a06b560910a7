"""Unit tests of the G1 station's small systems, one LeafSystem at a time."""
import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw

from common.envelope import GRIPPER_OPEN
from common.errors import UserError
from common.types import ArmParameters, ControlParameters
from systems.g1.hand_motion import ArmPlan, HandMotionSource, closing_fraction
from systems.g1.joint_targets import JointTargets, finger_target


def test_closing_fraction_ramps_after_close_and_back_after_open():
    assert closing_fraction(0.5, [1.0], [], ramp=0.4) == 0.0
    assert closing_fraction(1.2, [1.0], [], ramp=0.4) == pytest.approx(0.5)
    assert closing_fraction(2.0, [1.0], [3.0], ramp=0.4) == 1.0
    assert closing_fraction(3.2, [1.0], [3.0], ramp=0.4) == pytest.approx(0.5)
    assert closing_fraction(5.0, [1.0], [3.0], ramp=0.4) == 0.0


def test_closing_fraction_event_before_zero_is_already_closed():
    assert closing_fraction(0.0, [-1.0], [], ramp=0.4) == 1.0


def test_finger_target_interpolates_between_open_and_angle():
    assert finger_target(0.0, 0.3, -0.3) == pytest.approx(-0.3)
    assert finger_target(1.0, 0.3, -0.3) == pytest.approx(0.3)
    assert finger_target(0.5, 0.3, -0.3) == pytest.approx(0.0)
    assert finger_target(7.0, 0.3, -0.3) == pytest.approx(0.3)  # clipped


def _plan(z0, z1):
    return ArmPlan(times=(0.0, 1.0), poses=(RigidTransform([0.3, 0, z0]), RigidTransform([0.3, 0, z1])))


def test_hand_motion_interpolates_waypoints_and_holds_after_last():
    system = HandMotionSource(plans={"left": _plan(0.9, 0.9), "right": _plan(0.8, 1.0)}, gripper_ramp=0.2)
    context = system.CreateDefaultContext()
    context.SetTime(0.5)
    assert system.get_pose_output_port("right").Eval(context).translation()[2] == pytest.approx(0.9)
    context.SetTime(3.0)
    assert system.get_pose_output_port("right").Eval(context).translation()[2] == pytest.approx(1.0)
    assert system.get_pose_output_port("left").Eval(context).translation()[2] == pytest.approx(0.9)


def test_hand_motion_interpolates_rotation():
    R0, R1 = RollPitchYaw(0, 0, 0), RollPitchYaw(0, 0.8, 0)
    plan = ArmPlan(times=(0.0, 2.0), poses=(RigidTransform(R0, [0, 0, 1]), RigidTransform(R1, [0, 0, 1])))
    system = HandMotionSource(plans={"left": plan, "right": plan}, gripper_ramp=0.2)
    context = system.CreateDefaultContext()
    context.SetTime(1.0)
    pitch = RollPitchYaw(system.get_pose_output_port("left").Eval(context).rotation()).pitch_angle()
    assert pitch == pytest.approx(0.4, abs=1e-6)


def _params(left_angle, right_angle):
    arm = lambda a: ArmParameters(K=(3, 3, 3), D=(2, 2, 2), gripper_angle=a)  # noqa: E731
    return ControlParameters(left=arm(left_angle), right=arm(right_angle))


def _targets():
    # 6 robot positions: 0 held, 1-2 active, 3-4 left fingers, 5 right finger; actuators
    # in a different order than positions to check the reordering.
    return JointTargets(hold_positions=[0.7, 0, 0, 0, 0, 0], active_indices=[1, 2],
                        finger_indices={"left": [3, 4], "right": [5]},
                        actuator_order=[5, 4, 3, 2, 1, 0], open_angle=GRIPPER_OPEN, period=0.02)


def test_joint_targets_orders_output_by_actuator_and_applies_gripper_angle():
    system = _targets()
    context = system.CreateDefaultContext()
    system.GetInputPort("arm_position").FixValue(context, [0.1, 0.2])
    system.GetInputPort("arm_velocity").FixValue(context, [1.0, 2.0])
    system.GetInputPort("gripper_command").FixValue(context, [1.0, 0.0])
    system.GetInputPort("control_parameters").FixValue(context, Value(_params(0.25, 0.4)))
    x = system.compute(context)
    q, v = x[:6], x[6:]
    # positions [0.7, 0.1, 0.2, 0.25, 0.25, open] in actuator order (reversed)
    np.testing.assert_allclose(q, [GRIPPER_OPEN, 0.25, 0.25, 0.2, 0.1, 0.7])
    np.testing.assert_allclose(v, [0, 0, 0, 2.0, 1.0, 0])


def test_joint_targets_output_is_held_between_control_samples():
    system = _targets()
    context = system.CreateDefaultContext()
    for name, value in (("arm_position", [0.1, 0.2]), ("arm_velocity", [0, 0]), ("gripper_command", [0, 0])):
        system.GetInputPort(name).FixValue(context, value)
    system.GetInputPort("control_parameters").FixValue(context, Value(_params(0.2, 0.2)))
    before = system.get_output_port().Eval(context).copy()
    system.GetInputPort("arm_position").FixValue(context, [0.5, 0.5])
    np.testing.assert_array_equal(system.get_output_port().Eval(context), before)


def test_joint_targets_rejects_gripper_angle_outside_finger_limits():
    system = _targets()
    context = system.CreateDefaultContext()
    for name, value in (("arm_position", [0, 0]), ("arm_velocity", [0, 0]), ("gripper_command", [1, 1])):
        system.GetInputPort(name).FixValue(context, value)
    system.GetInputPort("control_parameters").FixValue(context, Value(_params(2.0, 0.2)))
    with pytest.raises(UserError, match="control_parameters.left"):
        system.compute(context)
