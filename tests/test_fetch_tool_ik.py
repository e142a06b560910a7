"""Unit tests of FetchToolIk (systems/fetch/tool_ik.py) alone: inputs fixed, its periodic
update run by a short Simulator on the system alone, and compared with Drake's
DifferentialInverseKinematicsIntegrator, whose step it takes."""

import numpy as np
import pytest
from fetch_system_fixtures import Q8_BENT, robot_x
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import DifferentialInverseKinematicsIntegrator
from pydrake.systems.analysis import Simulator

from diagrams.fetch.pipeline import make_diff_ik
from models.fetch.robot import ARM8, JOINTS, TOOL_FRAME, tool_rotation
from systems.fetch.tool_ik import FetchToolIk

PERIOD = 0.02


def _fixed(system, x, X_WE, use_robot_state, port="X_WE_desired"):
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, x)
    system.GetInputPort(port).FixValue(context, X_WE)
    system.GetInputPort("use_robot_state").FixValue(context, use_robot_state)
    simulator = Simulator(system, context)
    simulator.Initialize()
    return simulator, context


def _target(kin, x, offset=(0.05, -0.04, -0.06)):
    X = kin.X_WT(x[:15])
    return RigidTransform(tool_rotation(0.3), X.translation() + np.asarray(offset))


def test_tool_ik_takes_the_step_of_drakes_integrator(control_plant, kin):
    """Driven towards the same tool pose from the same positions, it reaches the same joint
    positions as Drake's DifferentialInverseKinematicsIntegrator, period by period."""
    x = robot_x(q8=Q8_BENT)
    X_WE = _target(kin, x)
    ours = make_diff_ik(control_plant, kin, PERIOD)
    assert isinstance(ours, FetchToolIk)
    params = ours.parameters
    drake = DifferentialInverseKinematicsIntegrator(control_plant, control_plant.world_frame(),
                                                    control_plant.GetFrameByName(TOOL_FRAME), PERIOD, params)
    sim_ours, ctx_ours = _fixed(ours, x, X_WE, False)
    sim_drake, ctx_drake = _fixed(drake, x, X_WE, False, port="X_AE_desired")
    for k in range(1, 8):
        sim_ours.AdvanceTo(k * PERIOD + 1e-9)
        sim_drake.AdvanceTo(k * PERIOD + 1e-9)
        q_ours = ours.GetOutputPort("joint_positions").Eval(ctx_ours)
        q_drake = drake.GetOutputPort("joint_positions").Eval(ctx_drake)
        np.testing.assert_allclose(q_ours, q_drake, atol=1e-9)
    assert np.linalg.norm(q_ours - x[:15]) > 1e-3  # it moved


def test_tool_ik_moves_only_the_arm_towards_the_desired_tool_pose(control_plant, kin):
    x = robot_x(q8=Q8_BENT)
    X_WE = _target(kin, x)
    system = make_diff_ik(control_plant, kin, PERIOD)
    simulator, context = _fixed(system, x, X_WE, False)
    start = np.linalg.norm(kin.X_WT(x[:15]).translation() - X_WE.translation())
    simulator.AdvanceTo(0.5)
    q = system.GetOutputPort("joint_positions").Eval(context)
    arm = [JOINTS.index(n) for n in ARM8[1:]]
    others = [i for i in range(len(JOINTS)) if i not in arm]
    np.testing.assert_allclose(q[others], x[:15][others], atol=1e-9)
    assert np.linalg.norm(kin.X_WT(q).translation() - X_WE.translation()) < 0.2 * start


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.05, -0.04, -0.06)])
def test_tool_ik_follows_the_measured_positions_while_the_arm_does_not_use_it(control_plant, kin, offset):
    """With use_robot_state (idle, joint-space phases) nothing is solved: the held positions
    are the measured ones, whatever the desired pose."""
    x = robot_x(q8=Q8_BENT)
    system = make_diff_ik(control_plant, kin, PERIOD)
    simulator, context = _fixed(system, x, _target(kin, x, offset), True)
    simulator.AdvanceTo(0.2)
    np.testing.assert_array_equal(system.GetOutputPort("joint_positions").Eval(context), x[:15])
    moved = x.copy()
    moved[JOINTS.index("shoulder_pan_joint")] += 0.1
    system.GetInputPort("robot_state").FixValue(context, moved)
    simulator.AdvanceTo(0.3)
    np.testing.assert_array_equal(system.GetOutputPort("joint_positions").Eval(context), moved[:15])


def test_tool_ik_rejects_parameters_for_another_period(control_plant, kin):
    params = make_diff_ik(control_plant, kin, PERIOD).parameters
    with pytest.raises(ValueError, match="time step"):
        FetchToolIk(plant=control_plant, frame_E=control_plant.GetFrameByName(TOOL_FRAME), period=0.01, params=params)
