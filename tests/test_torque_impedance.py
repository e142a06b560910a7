"""TorqueImpedance (systems/g1/torque_impedance.py): the law evaluated with fixed inputs, and
the effective stiffness of the torque-controlled G1 arm in a short simulation (a known
force pushes the hand; ΔF/Δx per axis against the retrieved K)."""
from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.common.value import Value
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, Multiplexer

from common.types import ARMS, ArmParameters, ControlParameters
from diagrams.g1.station import actuator_order, add_arm_torque_input
from diagrams.g1.torque_control import torque_gains
from models.g1.config import load_station_config
from models.g1.robot import add_g1, arm_joint_names, make_control_plant
from systems.g1.gravity_compensation import GravityCompensation
from systems.g1.torque_impedance import TorqueImpedance

ARM = "right"


@pytest.fixture(scope="module")
def cfg():
    return load_station_config()


@pytest.fixture(scope="module")
def control(cfg):
    return make_control_plant(cfg, cfg.default_posture)


def params(K, D):
    arm = ArmParameters(K=tuple(K), D=tuple(D), gripper_angle=0.0)
    return ControlParameters(left=arm, right=arm)


def make(control, cfg, *, K=(3.0, 3.0, 3.0), D=(2.0, 2.0, 2.0), X_WD=None, v=None):
    plant = control.plant
    hand = plant.GetFrameByName(f"{ARM}_hand", control.g1)
    system = TorqueImpedance(plant=plant, arm=ARM, hand_frame=hand, joint_names=arm_joint_names(ARM),
                             posture=control.q0, period=cfg.plant.time_step, gains=torque_gains(cfg),
                             k_scale=cfg.impedance.k_si_per_unit, d_scale=cfg.impedance.d_si_per_unit)
    context = system.CreateDefaultContext()
    v = np.zeros(plant.num_velocities()) if v is None else v
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([control.q0, v]))
    system.GetInputPort("control_parameters").FixValue(context, params(K, D))
    system.GetInputPort("X_WD").FixValue(context, control.hand_pose(ARM) if X_WD is None else X_WD)
    system.GetInputPort("V_WD").FixValue(context, np.zeros(6))
    return system, context


def model_terms(control):
    """(gravity-compensating torques, 6 x 7 hand Jacobian) of the right arm at q0."""
    plant = control.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, control.q0)
    idx = [plant.GetJointByName(n).velocity_start() for n in arm_joint_names(ARM)]
    g = -plant.CalcGravityGeneralizedForces(ctx)[idx]
    J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, plant.GetFrameByName(f"{ARM}_hand"),
                                          np.zeros(3), plant.world_frame(), plant.world_frame())[:, idx]
    return g, J


def test_zero_error_at_rest_gives_the_gravity_compensation(control, cfg):
    system, context = make(control, cfg)
    g, _ = model_terms(control)
    tau = system.GetOutputPort("arm_torque").Eval(context)
    assert np.abs(g).max() > 0.5  # the arm does carry its weight here
    np.testing.assert_allclose(tau, g, atol=1e-9)
    np.testing.assert_allclose(system.GetOutputPort("virtual_force").Eval(context), 0.0, atol=1e-12)


def test_a_displacement_along_x_gives_jacobian_transpose_k_dx(control, cfg):
    K = (4.0, 2.0, 3.0)
    X_WH = control.hand_pose(ARM)
    dx = np.array([0.01, 0.0, 0.0])
    system, context = make(control, cfg, K=K, X_WD=RigidTransform(X_WH.rotation(), X_WH.translation() + dx))
    g, J = model_terms(control)
    K_si = cfg.impedance.k_si_per_unit * np.asarray(K)
    expected = g + J.T @ np.concatenate([np.zeros(3), K_si * dx])
    np.testing.assert_allclose(system.GetOutputPort("arm_torque").Eval(context), expected, atol=1e-9)
    # The proxy is the hand force the spring balances: the hand behind its target reads -K dx.
    np.testing.assert_allclose(system.GetOutputPort("virtual_force").Eval(context), -K_si * dx, atol=1e-9)


def test_damping_opposes_the_arm_velocity(control, cfg):
    plant = control.plant
    v = np.zeros(plant.num_velocities())
    idx = [plant.GetJointByName(n).velocity_start() for n in arm_joint_names(ARM)]
    v[idx] = 0.2
    system, context = make(control, cfg, v=v)
    g, _ = model_terms(control)
    tau = system.GetOutputPort("arm_torque").Eval(context)
    assert float((tau - g) @ v[idx]) < 0.0


def test_torques_are_clamped_to_the_effort_limits_and_counted(control, cfg):
    X_WH = control.hand_pose(ARM)
    far = RigidTransform(X_WH.rotation(), X_WH.translation() + [0.0, 0.0, 1.0])
    system, context = make(control, cfg, K=(20.0, 20.0, 20.0), X_WD=far)
    limits = np.array([control.plant.GetJointActuatorByName(f"{n}_actuator").effort_limit()
                       for n in arm_joint_names(ARM)])
    tau = system.GetOutputPort("arm_torque").Eval(context)
    assert np.all(np.abs(tau) <= limits + 1e-12)
    assert np.any(np.isclose(np.abs(tau), limits))
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.025)  # events at 0, 0.01, 0.02
    assert system.GetOutputPort("saturations").Eval(context)[0] == 3


def pushed_arm_diagram(cfg):
    """Both arms torque-controlled toward their initial hand poses, the other joints
    PD-held (the G1 alone, no scene); inputs "gains" (ControlParameters) and "push" (the
    plant's applied spatial forces). Returns (diagram, plant, right hand frame, the right
    hand's desired position)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(cfg.plant, builder)
    torque_joints = frozenset(n for side in ARMS for n in arm_joint_names(side))
    g1 = add_g1(plant, cfg, actuators=True, effort_joints=torque_joints)
    plant.Finalize()
    control = make_control_plant(cfg, cfg.default_posture)
    plant.SetDefaultPositions(g1, control.q0)
    order = actuator_order(plant, g1)
    actuated = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices(g1)]
    gravity = builder.AddSystem(GravityCompensation(control_plant=control.plant, actuator_order=order,
                                                    period=cfg.control.diff_ik_period,
                                                    exclude=[n in torque_joints for n in actuated]))
    builder.Connect(plant.get_state_output_port(g1), gravity.GetInputPort("robot_state"))
    desired = builder.AddSystem(ConstantVectorSource(np.concatenate([control.q0[order], np.zeros(len(order))])))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(g1))
    mux = builder.AddSystem(Multiplexer([7, 7]))
    gain_ports = []
    for i, side in enumerate(ARMS):
        hand = control.plant.GetFrameByName(f"{side}_hand", control.g1)
        tq = builder.AddSystem(TorqueImpedance(
            plant=control.plant, arm=side, hand_frame=hand, joint_names=arm_joint_names(side), posture=control.q0,
            period=cfg.plant.time_step, gains=torque_gains(cfg), k_scale=cfg.impedance.k_si_per_unit,
            d_scale=cfg.impedance.d_si_per_unit, monitor_period=0.5))
        builder.Connect(plant.get_state_output_port(g1), tq.GetInputPort("robot_state"))
        gain_ports.append(tq.GetInputPort("control_parameters"))
        X = builder.AddSystem(ConstantValueSource(Value(control.hand_pose(side))))
        builder.Connect(X.get_output_port(), tq.GetInputPort("X_WD"))
        V = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
        builder.Connect(V.get_output_port(), tq.GetInputPort("V_WD"))
        builder.Connect(tq.GetOutputPort("arm_torque"), mux.get_input_port(i))
    builder.ExportInput(gain_ports[0], "gains")
    builder.ConnectInput("gains", gain_ports[1])
    arm_torque = add_arm_torque_input(builder, gravity.GetOutputPort("actuation"),
                                      plant.get_actuation_input_port(g1), actuated)
    builder.Connect(mux.get_output_port(), arm_torque)
    builder.ExportInput(plant.get_applied_spatial_force_input_port(), "push")
    hand = plant.GetFrameByName(f"{ARM}_hand", g1)
    return builder.Build(), plant, hand, control.hand_pose(ARM).translation()


@pytest.fixture(scope="module")
def pushed_arm(cfg):
    return pushed_arm_diagram(cfg)


def settle_under_push(pushed_arm, K, force, duration=1.5):
    """The right hand's position [m] after `duration` with `force` [N, world] on its hand
    point and stiffness K (paper scale, both arms)."""
    diagram, plant, hand, _ = pushed_arm
    push = ExternallyAppliedSpatialForce()
    push.body_index = hand.body().index()
    push.p_BoBq_B = hand.GetFixedPoseInBodyFrame().translation()
    push.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(force, dtype=float))
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("gains").FixValue(context, params(K, (2.0, 2.0, 2.0)))
    diagram.GetInputPort("push").FixValue(context, Value([push]))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(duration)
    return hand.CalcPoseInWorld(plant.GetMyContextFromRoot(context)).translation()


# The databases' K range (paper scale): 1.5 (follow surface) to 6 (dual placement, left).
@pytest.mark.parametrize("K", [1.5, 6.0])
def test_effective_stiffness_matches_the_retrieved_k_per_axis(cfg, pushed_arm, K):
    F = 5.0
    K_si = cfg.impedance.k_si_per_unit * K
    x_d = pushed_arm[3]
    rest = settle_under_push(pushed_arm, (K, K, K), (0.0, 0.0, 0.0))
    assert np.linalg.norm(rest - x_d) < 1e-3  # gravity compensated: the hand stays put
    for axis in range(3):
        force = np.zeros(3)
        force[axis] = F
        pushed = settle_under_push(pushed_arm, (K, K, K), force)
        k_eff = F / (pushed[axis] - rest[axis])
        # (the goal was 20 %; the static balance gives K exactly, measured within 2 %)
        assert abs(k_eff - K_si) / K_si < 0.05, f"axis {'xyz'[axis]}: {k_eff:.0f} N/m vs K {K_si:.0f} N/m"
