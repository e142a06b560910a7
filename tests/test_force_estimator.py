"""ExternalForceEstimator on a small PD-actuated 3-link spatial arm (inline URDF, discrete
SAP plant): free motion reads zero, an applied force and a push against a fixed box are
recovered, and only the arm's own joints matter.

Tolerances. The observer is exact for the discrete plant's own dynamics, so in free motion
the estimate is zero to rounding (1e-6 N asserted). A force through the hand point is
recovered to the damped-least-squares bias (< 0.5 % here) once the first-order lag has
settled (10 time constants). In contact, the contact point is on the fingertip sphere's
surface, not at the estimator's hand point, and SAP's regularised friction adds tangential
force: 5 % of the force magnitude is asserted there.
"""
from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import JacobianWrtVariable, PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from common.errors import UserError
from systems.g1.force_estimator import ExternalForceEstimator

TIME_STEP = 0.002
# Fingertip sphere: centre on the last link's x axis, and its radius.
P_TIP = np.array([0.25, 0.0, 0.0])
TIP_RADIUS = 0.01
KP = 80.0
KD = 4.0

ARM_URDF = f"""<?xml version="1.0"?>
<robot name="arm">
  <link name="base">
    <inertial><mass value="3.0"/><inertia ixx="0.02" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="l1">
    <inertial><origin xyz="0 0 0.15"/><mass value="1.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.15 0 0"/><mass value="0.8"/>
      <inertia ixx="0.002" iyy="0.008" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="l3">
    <inertial><origin xyz="0.12 0.01 0"/><mass value="0.5"/>
      <inertia ixx="0.001" iyy="0.004" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="{P_TIP[0]} 0 0"/><geometry><sphere radius="{TIP_RADIUS}"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="200" velocity="20"/><dynamics damping="0.3"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="200" velocity="20"/><dynamics damping="0.1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="200" velocity="20"/></joint>
</robot>
"""

Q_HOME = np.array([0.4, 0.5, 0.8])


def build_station(*, arms=("arm",), box_top_z=None, q_desired=Q_HOME, q_initial=Q_HOME,
                  floating=False):
    """Arm(s) welded at the origin (spaced along y; or floating freely), PD actuators holding
    `q_desired`, one estimator per arm; optionally a fixed box whose top is at `box_top_z`
    under the tip."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=TIME_STEP, discrete_contact_approximation="sap", contact_model="point"), builder)
    instances = {}
    for k, arm in enumerate(arms):
        instance = Parser(plant, arm).AddModelsFromString(ARM_URDF, "urdf")[0]
        if not floating:
            plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", instance),
                             RigidTransform([0.0, 1.0 * k, 0.0]))
        for name in ("j1", "j2", "j3"):
            actuator = plant.AddJointActuator(f"{name}_motor", plant.GetJointByName(name, instance))
            actuator.set_controller_gains(PdControllerGains(p=KP, d=KD))
        instances[arm] = instance
    if box_top_z is not None:
        plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform([0.4, 0.0, box_top_z - 0.1]), Box(0.6, 0.6, 0.2),
            "box", CoulombFriction(0.5, 0.5))
    plant.Finalize()

    estimators = {}
    for arm, instance in instances.items():
        joints = [plant.GetJointByName(n, instance) for n in ("j1", "j2", "j3")]
        est = builder.AddSystem(ExternalForceEstimator(
            plant=plant, hand_frame=plant.GetFrameByName("l3", instance), p_HP=P_TIP,
            velocity_indices=[j.velocity_start() for j in joints], name=f"estimator_{arm}"))
        builder.Connect(plant.get_state_output_port(), est.get_state_input_port())
        builder.Connect(plant.get_net_actuation_output_port(), est.get_actuation_input_port())
        estimators[arm] = est
    loggers = {arm: LogVectorOutput(e.get_F_ext_output_port(), builder, publish_period=TIME_STEP)
               for arm, e in estimators.items()}
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for instance in instances.values():
        plant.get_desired_state_input_port(instance).FixValue(
            plant_context, np.concatenate((q_desired, np.zeros(3))))
        q = plant.GetPositions(plant_context, instance)
        q[-3:] = q_initial  # a floating base's 7 positions come first
        plant.SetPositions(plant_context, instance, q)
    plant.get_applied_spatial_force_input_port().FixValue(plant_context, [])
    return diagram, plant, context, instances, estimators, loggers


def tip_force(plant, instance, F_W, p_tip=P_TIP):
    f = ExternallyAppliedSpatialForce()
    f.body_index = plant.GetBodyByName("l3", instance).index()
    f.p_BoBq_B = p_tip
    f.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(F_W, dtype=float))
    return f


def test_free_motion_reads_zero_force():
    """PD step with gravity, Coriolis and joint damping at work (peak joint speed ≈ 13
    rad/s): no external force, and the estimate is zero to rounding."""
    q_initial = Q_HOME + np.array([-0.6, -0.5, 0.7])
    diagram, plant, context, _, estimators, loggers = build_station(
        q_desired=Q_HOME, q_initial=q_initial)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.5)
    F = loggers["arm"].FindLog(context).data()
    assert np.abs(F).max() < 1e-6
    assert np.abs(estimators["arm"].get_tau_ext_output_port().Eval(
        estimators["arm"].GetMyContextFromRoot(context))).max() < 1e-6
    # The test means something only if the arm actually travelled.
    q = plant.GetPositions(plant.GetMyContextFromRoot(context))
    assert np.linalg.norm(q - q_initial) > 0.8


def test_applied_force_step_is_recovered_after_a_first_order_lag():
    diagram, plant, context, instances, estimators, loggers = build_station()
    estimator = estimators["arm"]
    simulator = Simulator(diagram, context)
    t0 = 0.1
    simulator.AdvanceTo(t0)
    F_true = np.array([3.0, -2.0, 5.0])
    plant.get_applied_spatial_force_input_port().FixValue(
        plant.GetMyMutableContextFromRoot(context), [tip_force(plant, instances["arm"], F_true)])
    tau = estimator.time_constant
    simulator.AdvanceTo(t0 + 12 * tau)
    log = loggers["arm"].FindLog(context)
    t, F = log.sample_times(), log.data()

    # Settled: the force through the hand point is recovered.
    assert np.linalg.norm(F[:, -1] - F_true) < 0.005 * np.linalg.norm(F_true)
    # Before the step: nothing.
    assert np.abs(F[:, t <= t0]).max() < 1e-6
    # First-order lag, no extra delay: the sample at t0 + k h is the observer's exact ZOH
    # response to the force the plant applied over [t0, t0 + k h]. The projection on the
    # true force crosses 63.2 % at 1/K_O (within one sample)...
    fraction = (F_true @ F) / (F_true @ F_true)
    t63 = t[np.argmax(fraction >= 1.0 - np.exp(-1.0))] - t0
    assert t63 == pytest.approx(tau, abs=TIME_STEP + 1e-9)
    # ...and follows the lag curve all along, while the arm deflects under the force.
    after = t > t0
    model = 1.0 - np.exp(-(t[after] - t0) / tau)
    assert np.abs(fraction[after] - model).max() < 0.005


def test_push_against_fixed_box_matches_true_contact_force():
    # Tip centre at the home pose; the box top 2 cm above it, so the PD presses into it.
    diagram0, plant0, context0, instances0, *_ = build_station()
    X_WL3 = plant0.EvalBodyPoseInWorld(plant0.GetMyContextFromRoot(context0),
                                       plant0.GetBodyByName("l3", instances0["arm"]))
    p_tip_W = X_WL3 @ P_TIP
    box_top_z = p_tip_W[2] - TIP_RADIUS + 0.02
    diagram, plant, context, instances, estimators, loggers = build_station(
        box_top_z=box_top_z, q_initial=Q_HOME + np.array([0.0, -0.15, -0.1]))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(1.0)

    plant_context = plant.GetMyContextFromRoot(context)
    contacts = plant.get_contact_results_output_port().Eval(plant_context)
    l3 = plant.GetBodyByName("l3", instances["arm"]).index()
    F_contact = np.zeros(3)
    for i in range(contacts.num_point_pair_contacts()):
        info = contacts.point_pair_contact_info(i)
        if info.bodyB_index() == l3:
            F_contact += info.contact_force()
        elif info.bodyA_index() == l3:
            F_contact -= info.contact_force()
    F_est = estimators["arm"].get_F_ext_output_port().Eval(
        estimators["arm"].GetMyContextFromRoot(context))
    assert F_contact[2] > 2.0, "the tip must press on the box"
    assert np.linalg.norm(F_est - F_contact) < 0.05 * np.linalg.norm(F_contact)


def test_estimator_on_one_arm_of_a_larger_plant_sees_only_its_arm():
    diagram, plant, context, instances, estimators, loggers = build_station(arms=("left", "right"))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.02)
    F_true = np.array([-4.0, 1.0, 2.0])
    plant.get_applied_spatial_force_input_port().FixValue(
        plant.GetMyMutableContextFromRoot(context), [tip_force(plant, instances["right"], F_true)])
    simulator.AdvanceTo(0.3)
    read = {arm: e.get_F_ext_output_port().Eval(e.GetMyContextFromRoot(context))
            for arm, e in estimators.items()}
    assert np.linalg.norm(read["right"] - F_true) < 0.005 * np.linalg.norm(F_true)
    assert np.abs(read["left"]).max() < 1e-6


def test_estimator_on_a_floating_base_arm_recovers_the_joint_torques_exactly():
    """The arm's joints are a subset of a floating system's velocities (a humanoid's arm).
    The whole system falls and tumbles under a force at the tip, so the arm-joint torques
    Jᵀ F change as it turns: the residual is exactly those torques through the lag."""
    diagram, plant, context, instances, estimators, loggers = build_station(floating=True)
    assert plant.num_velocities() == 9
    estimator = estimators["arm"]
    estimator_context = estimator.GetMyContextFromRoot(context)
    plant_context = plant.GetMyContextFromRoot(context)
    arm_rows = [plant.GetJointByName(n).velocity_start() for n in ("j1", "j2", "j3")]
    simulator = Simulator(diagram, context)
    n0 = 10  # steps before the force; times are n · h, exactly Drake's event times
    simulator.AdvanceTo(n0 * TIME_STEP)
    F_true = np.array([2.0, 3.0, -1.0])
    plant.get_applied_spatial_force_input_port().FixValue(
        plant.GetMyMutableContextFromRoot(context), [tip_force(plant, instances["arm"], F_true)])
    beta = 1.0 - np.exp(-TIME_STEP / estimator.time_constant)
    tau_filtered = np.zeros(3)
    for n in range(n0 + 1, n0 + 151):
        # The torque the plant applies over the next step, from the current configuration.
        J = plant.CalcJacobianTranslationalVelocity(
            plant_context, JacobianWrtVariable.kV, plant.GetFrameByName("l3"), P_TIP,
            plant.world_frame(), plant.world_frame())[:, arm_rows]
        tau_filtered += beta * (J.T @ F_true - tau_filtered)
        # Runs the events at (n − 1) h: the plant's step (an unrestricted update, which
        # Drake runs first), then the estimator's update, which sees that step.
        simulator.AdvanceTo(n * TIME_STEP)
        tau_ext = estimator.get_tau_ext_output_port().Eval(estimator_context)
        np.testing.assert_allclose(tau_ext, tau_filtered, atol=1e-6)
    # It did tumble: the torques changed by much more than the tolerance.
    assert np.abs(J.T @ F_true - tau_filtered).max() > 1e-2


def test_bad_constructor_arguments_are_one_line_errors():
    _, plant, *_ = build_station()
    frame = plant.GetFrameByName("l3")
    for kwargs in ({"velocity_indices": []}, {"velocity_indices": [0, 0]},
                   {"velocity_indices": [0, 7]}, {"velocity_indices": [0], "observer_gain": -1.0},
                   {"velocity_indices": [0], "period": 0.0}):
        with pytest.raises(UserError) as info:
            ExternalForceEstimator(plant=plant, hand_frame=frame, **kwargs)
        assert "\n" not in str(info.value)
