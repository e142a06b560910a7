"""The arms' torque-mode wiring of the G1 tabletop (`--control torque`), beside the position
path's impedance → differential IK → joint PD in diagrams/g1/pipeline.py:

    HandMotionSource ─► X_WD, V_WD ─► TorqueImpedance_{side} (K, D from control_parameters)
    station.robot_state ─────────────► TorqueImpedance_{side} ─► arm_torque_mux ─► station.arm_torque
    station.robot_state, net_actuation ─► ExternalForceEstimator_{side} (telemetry only)
    HandMotionSource.gripper_command ─► JointTargets ─► station.desired_state (waist, fingers)

The station must be built with arm_control="torque" (diagrams/g1/station.py).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource, Multiplexer

from common.types import ARMS
from diagrams.g1.station import G1Station, actuator_order
from models.g1.config import G1StationConfig
from models.g1.robot import arm_joint_names, finger_joint_names
from systems.g1.force_estimator import ExternalForceEstimator
from systems.g1.joint_targets import JointTargets
from systems.g1.torque_impedance import TorqueGains, TorqueImpedance


def torque_gains(cfg: G1StationConfig) -> TorqueGains:
    t = cfg.torque
    return TorqueGains(rotational_stiffness=t.rotational_stiffness, rotational_damping=t.rotational_damping,
                       posture_stiffness=t.posture_stiffness, posture_damping=t.posture_damping,
                       singular_damping=t.singular_damping)


def add_torque_arms(builder, *, station, st: G1Station, cfg: G1StationConfig, params_port, hand_motion):
    """Adds the torque-mode controllers of both arms and the joint targets of the other
    joints; returns (per arm: the virtual-force port, the force estimator's F_ext port)."""
    control = st.control
    plant = control.plant
    virtual, estimated = {}, {}
    mux = builder.AddNamedSystem("arm_torque_mux", Multiplexer([len(arm_joint_names(s)) for s in ARMS]))
    ic = cfg.impedance
    for i, side in enumerate(ARMS):
        hand = plant.GetFrameByName(f"{side}_hand", control.g1)
        tq = builder.AddSystem(TorqueImpedance(
            plant=plant, arm=side, hand_frame=hand, joint_names=arm_joint_names(side), posture=control.q0,
            period=st.plant.time_step(), gains=torque_gains(cfg), k_scale=ic.k_si_per_unit,
            d_scale=ic.d_si_per_unit, monitor_period=2 * cfg.control.diff_ik_period))
        builder.Connect(station.GetOutputPort("robot_state"), tq.GetInputPort("robot_state"))
        builder.Connect(params_port, tq.GetInputPort("control_parameters"))
        builder.Connect(hand_motion.get_pose_output_port(side), tq.GetInputPort("X_WD"))
        builder.Connect(hand_motion.get_velocity_output_port(side), tq.GetInputPort("V_WD"))
        builder.Connect(tq.GetOutputPort("arm_torque"), mux.get_input_port(i))
        virtual[side] = tq.GetOutputPort("virtual_force")
        # The momentum observer reads the applied torques as in position mode (telemetry).
        velocity_indices = [plant.GetJointByName(n).velocity_start() for n in arm_joint_names(side)]
        est = builder.AddSystem(ExternalForceEstimator(
            plant=plant, hand_frame=hand, velocity_indices=velocity_indices,
            observer_gain=ic.observer_gain, name=f"force_estimator_{side}"))
        builder.Connect(station.GetOutputPort("robot_state"), est.get_state_input_port())
        builder.Connect(station.GetOutputPort("net_actuation"), est.get_actuation_input_port())
        estimated[side] = est.get_F_ext_output_port()
    builder.Connect(mux.get_output_port(), station.GetInputPort("arm_torque"))

    # Waist and fingers stay on the PD actuators; the arm entries of desired_state are
    # ignored by the plant (their actuators have no PD gains), held at the initial posture.
    active = np.sort([plant.GetJointByName(n).position_start() for side in ARMS for n in arm_joint_names(side)])
    finger_idx = {side: [plant.GetJointByName(n).position_start() for n in finger_joint_names(side)]
                  for side in ARMS}
    targets = builder.AddNamedSystem("joint_targets", JointTargets(
        hold_positions=control.q0, active_indices=active, finger_indices=finger_idx,
        actuator_order=actuator_order(st.plant, st.g1), open_angle=cfg.gripper.finger_lower,
        period=cfg.control.diff_ik_period,
        position_limits=(plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())))
    hold_q = builder.AddNamedSystem("arm_hold_position", ConstantVectorSource(control.q0[active]))
    hold_v = builder.AddNamedSystem("arm_hold_velocity", ConstantVectorSource(np.zeros(len(active))))
    builder.Connect(hold_q.get_output_port(), targets.GetInputPort("arm_position"))
    builder.Connect(hold_v.get_output_port(), targets.GetInputPort("arm_velocity"))
    builder.Connect(hand_motion.get_gripper_output_port(), targets.GetInputPort("gripper_command"))
    builder.Connect(params_port, targets.GetInputPort("control_parameters"))
    builder.Connect(targets.GetOutputPort("desired_state"), station.GetInputPort("desired_state"))
    return virtual, estimated
