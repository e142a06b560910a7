#!/usr/bin/env python3
"""Wall time of one CartesianImpedance update and one ExternalForceEstimator update.

    python benchmarks/impedance_update.py [--n 5000]

Goal: one controller update ≤ 1 ms (the 50 Hz loop leaves 20 ms). Timed are the update
handlers as Drake runs them (`CalcForcedDiscreteVariableUpdate` invokes the same handler as
the periodic event, input evaluation included), and, for the law, one whole simulator
period. The estimator runs on a humanoid-sized synthetic plant (floating pelvis, four
7-joint limbs, nv = 34, built inline; the G1 model is not used here) and on the 3-link
test arm. Prints median and p99 in microseconds.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from common.types import ArmParameters, ControlParameters
from systems.g1.force_estimator import ExternalForceEstimator
from systems.g1.impedance import PERIOD_S, CartesianImpedance

PLANT_STEP_S = 0.002


def _link(name, mass=1.0):
    return (f'<link name="{name}"><inertial><mass value="{mass}"/>'
            f'<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')


def synthetic_urdf(*, limbs: int, joints_per_limb: int) -> str:
    """A pelvis with `limbs` serial chains of alternating-axis revolute joints."""
    parts = ['<?xml version="1.0"?><robot name="bench">', _link("pelvis", 10.0)]
    axes = ("0 0 1", "0 1 0", "1 0 0")
    for limb in range(limbs):
        parent = "pelvis"
        for j in range(joints_per_limb):
            child = f"limb{limb}_link{j}"
            parts.append(_link(child, 0.8))
            offset = "0.1 0 0" if j else f"0 {0.2 * (limb - limbs / 2)} 0.3"
            parts.append(
                f'<joint name="limb{limb}_j{j}" type="revolute"><parent link="{parent}"/>'
                f'<child link="{child}"/><origin xyz="{offset}"/><axis xyz="{axes[j % 3]}"/>'
                f'<limit lower="-3" upper="3" effort="200" velocity="20"/></joint>')
            parent = child
    parts.append("</robot>")
    return "".join(parts)


def time_calls(fn, n: int) -> np.ndarray:
    samples = np.empty(n)
    for i in range(n):
        t = time.perf_counter()
        fn()
        samples[i] = time.perf_counter() - t
    return samples * 1e6


def report(label: str, us: np.ndarray) -> float:
    median, p99 = np.median(us), np.percentile(us, 99)
    print(f"{label:<58s} median {median:8.1f} us   p99 {p99:8.1f} us")
    return median


def bench_impedance(n: int) -> dict[str, float]:
    system = CartesianImpedance(arm="right")
    context = system.CreateDefaultContext()
    arm = ArmParameters(K=(3.0, 3.0, 5.0), D=(2.0, 2.0, 3.0), gripper_angle=0.0)
    system.get_control_parameters_input_port().FixValue(context, ControlParameters(left=arm, right=arm))
    system.get_X_WD_input_port().FixValue(context, RigidTransform([0.3, -0.2, 0.9]))
    system.get_F_ext_input_port().FixValue(context, np.array([0.5, -1.0, 2.0]))
    update = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, update)  # fills the discretisation cache
    out = {"impedance_update_us": report(
        "CartesianImpedance update (handler)",
        time_calls(lambda: system.CalcForcedDiscreteVariableUpdate(context, update), n))}

    simulator = Simulator(system, context)
    simulator.Initialize()
    steps = iter(range(1, 10 * n))
    out["impedance_sim_period_us"] = report(
        "CartesianImpedance one 50 Hz period (Simulator.AdvanceTo)",
        time_calls(lambda: simulator.AdvanceTo(next(steps) * PERIOD_S), n))
    return out


def bench_estimator(n: int, *, limbs: int, joints_per_limb: int, floating: bool, label: str) -> float:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=PLANT_STEP_S,
                                                      discrete_contact_approximation="sap"), builder)
    Parser(plant).AddModelsFromString(synthetic_urdf(limbs=limbs, joints_per_limb=joints_per_limb), "urdf")
    if not floating:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("pelvis"), RigidTransform())
    arm_joints = [plant.GetJointByName(f"limb0_j{j}") for j in range(joints_per_limb)]
    for joint_index in plant.GetJointIndices():
        joint = plant.get_joint(joint_index)
        if joint.num_velocities() == 1:
            plant.AddJointActuator(joint.name() + "_motor", joint).set_controller_gains(
                PdControllerGains(p=100.0, d=10.0))
    plant.Finalize()
    estimator = ExternalForceEstimator(
        plant=plant, hand_frame=plant.GetFrameByName(f"limb0_link{joints_per_limb - 1}"),
        p_HP=(0.1, 0.0, 0.0), velocity_indices=[j.velocity_start() for j in arm_joints])
    context = estimator.CreateDefaultContext()
    rng = np.random.default_rng(0)
    x = plant.GetPositionsAndVelocities(plant.CreateDefaultContext())
    x[plant.num_positions():] = rng.uniform(-1.0, 1.0, plant.num_velocities())
    estimator.get_state_input_port().FixValue(context, x)
    estimator.get_actuation_input_port().FixValue(context, rng.uniform(-1.0, 1.0, plant.num_actuators()))
    update = estimator.AllocateDiscreteVariables()
    estimator.CalcForcedDiscreteVariableUpdate(context, update)  # primes (records x)
    context.SetDiscreteState(update)
    return report(f"ExternalForceEstimator update, {label} (nv={plant.num_velocities()})",
                  time_calls(lambda: estimator.CalcForcedDiscreteVariableUpdate(context, update), n))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5000, help="timed calls per case")
    args = parser.parse_args(argv)
    medians = bench_impedance(args.n)
    medians["estimator_humanoid_us"] = bench_estimator(
        args.n, limbs=4, joints_per_limb=7, floating=True, label="humanoid-sized")
    medians["estimator_3link_us"] = bench_estimator(
        args.n, limbs=1, joints_per_limb=3, floating=False, label="3-link arm")
    print("medians [us]: " + ", ".join(f"{k}={v:.1f}" for k, v in medians.items()))
    ok = medians["impedance_update_us"] <= 1000.0
    print(f"controller update goal (<= 1 ms): {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
