#!/usr/bin/env python3
"""Effective stiffness of the G1's position-controlled hand: the K an object feels.

The whole pipeline runs (estimator, impedance law, differential IK, joint PD on the plant)
with the right hand's plan holding still and no objects; a known force is applied at the
hand point (the plant's applied-spatial-force input: an ExternallyAppliedSpatialForce on
the hand's body), one axis at a time, and the measured hand displacement at steady state
gives k_eff = ΔF / Δx per axis, compared with the law's K_SI.

    python benchmarks/g1_stiffness.py [--K 1.5,3,6] [--force 5] [--seed 0] [--no-compensation]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

# Each phase (+F along x, y, z in turn, each followed by no force) lasts this long [s]
# (four time constants of the deflection compensation's low-pass); the steady
# state is the mean over its last SETTLE_WINDOW.
PHASE_S = 1.2
SETTLE_WINDOW_S = 0.2
# The first (unloaded) phase is longer: the arm settles from its randomized start pose.
FIRST_PHASE_S = 1.5


def hold_still_instance(seed: int = 0):
    """g1/grasp_lift without objects, outcomes or motion: both hands hold their initial
    pose (the right arm in the work area, as the tool scenes start)."""
    from scenarios.g1.schema import load_scenario, sample_instance

    s = load_scenario("g1/wipe_table")
    right = dataclasses.replace(s.right, waypoints=[], close_at=[], open_at=[])
    s = dataclasses.replace(s, objects=[], right=right, outcomes=[])
    return sample_instance(s, seed)


def measure(K: float, D: float, *, force: float = 5.0, seed: int = 0, side: str = "right",
            compensate: bool = True) -> dict:
    """k_eff per axis [N/m] for paper-scale gains K, D on `side` (both arms get them);
    `compensate`: the joint-deflection compensation on or off (whatever the station file says)."""
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce
    from pydrake.systems.analysis import Simulator

    from common.types import ArmParameters, ControlParameters
    from diagrams.g1.pipeline import build_g1_pipeline, initialize_context
    from diagrams.g1.run import quiet_native_stdout
    from models.g1.config import load_station_config

    cfg = load_station_config()
    # The probe's push is unplanned contact: the contact reflex (which would hold the arm
    # and retreat) is disarmed by a deviation allowance of 1 m.
    cfg = dataclasses.replace(cfg, impedance=dataclasses.replace(
        cfg.impedance, reflex_max_deviation=1.0,
        compensate_deflection=compensate))
    arm = ArmParameters(K=(K, K, K), D=(D, D, D), gripper_angle=0.0)
    pipeline = build_g1_pipeline(hold_still_instance(seed), control_parameters=ControlParameters(
        left=arm, right=arm, note="stiffness probe"), camera=False, cfg=cfg)
    diagram, st = pipeline.diagram, pipeline.station
    plant = st.plant
    frame = plant.GetFrameByName(f"{side}_hand", st.g1)
    body, p_BH = frame.body(), frame.GetFixedPoseInBodyFrame().translation()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    initialize_context(pipeline, root)
    plant_context = plant.GetMyMutableContextFromRoot(root)
    port = plant.get_applied_spatial_force_input_port()
    cols = pipeline.telemetry_columns
    act = [cols.index(f"{side}_act_{a}") for a in "xyz"]

    def apply(f):
        F = ExternallyAppliedSpatialForce()
        F.body_index = body.index()
        F.p_BoBq_B = p_BH
        F.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(f, dtype=float))
        port.FixValue(plant_context, [F])

    def settle(t_end):
        samples = []
        dt = plant.time_step()
        while root.get_time() < t_end - 1e-9:
            sim.AdvanceTo(root.get_time() + dt)
            if root.get_time() >= t_end - SETTLE_WINDOW_S:
                tel = diagram.GetOutputPort("telemetry").Eval(root)
                samples.append([tel[i] for i in act])
        return np.mean(samples, axis=0)

    apply(np.zeros(3))
    with quiet_native_stdout():
        sim.Initialize()
        x0 = settle(FIRST_PHASE_S)
        k_eff, dx = [], []
        for i in range(3):
            f = np.zeros(3)
            f[i] = force
            apply(f)
            x = settle(root.get_time() + PHASE_S)
            apply(np.zeros(3))
            x_back = settle(root.get_time() + PHASE_S)
            d = float(x[i] - 0.5 * (x0[i] + x_back[i]))
            dx.append(d)
            k_eff.append(force / d if d > 0 else float("inf"))
            x0 = x_back
    K_si = K * cfg.impedance.k_si_per_unit
    return {"K": K, "D": D, "K_si": K_si, "force": force, "dx_m": dx, "k_eff": k_eff,
            "ratio": [k / K_si for k in k_eff]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", default="1.5,3,6", help="paper-scale K values (default: the database's range)")
    ap.add_argument("--D-ratio", type=float, default=1.0, help="D = this * sqrt(K) (ζ in paper units)")
    ap.add_argument("--force", type=float, default=5.0, help="applied force [N]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-compensation", action="store_true", help="without the joint-deflection compensation")
    args = ap.parse_args(argv)
    print("| K (paper) | K_SI [N/m] | k_eff x | k_eff y | k_eff z | k_eff / K_SI (x, y, z) |")
    print("|---|---|---|---|---|---|")
    for K in (float(x) for x in args.K.split(",")):
        r = measure(K, args.D_ratio * np.sqrt(K), force=args.force, seed=args.seed,
                    compensate=not args.no_compensation)
        print(f"| {K:g} | {r['K_si']:.0f} | " + " | ".join(f"{k:.0f}" for k in r["k_eff"]) + " | "
              + ", ".join(f"{q:.2f}" for q in r["ratio"]) + " |", flush=True)
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
