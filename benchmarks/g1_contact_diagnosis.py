#!/usr/bin/env python3
"""Why the G1's position-controlled arm stays stiff against an unexpected obstacle.

For one obstacle run per scene (label pinned, retrieved gains, `--perturb obstacle`), the
whole pipeline is stepped at the plant's 10 ms and, at every step, reads what the
telemetry does not keep:

* the true contact force on the obstacle per robot body (the plant's contact results:
  which bodies touch it — the gripper's palm and fingers, or the wrist and forearm);
* the force estimator's F_ext at the hand point and the admittance offset e;
* the desired, commanded (compliant) and measured hand position;
* every arm joint's actuator torque against its effort limit;
* whether the contact reflex latched (time, force, phase).

One figure per scene goes to docs/img/contact_<scene>.png; the numbers the figure shows
are printed (and written to --json).

    python benchmarks/g1_contact_diagnosis.py [--scenarios g1/grasp_lift,...] [--seed-offset 0]
        [--gains K,D] [--out docs/img] [--json out/bench/g1_contact_diagnosis.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

AFFECTED = ("g1/grasp_lift", "g1/apply_pressure", "g1/dual_placement", "g1/lift_paper_cup",
            "g1/pick_tomato", "g1/lift_plush_toy")


def body_forces(plant, context_plant, contact_results, obstacle_body) -> dict[str, float]:
    """|force| on the obstacle per other body, summed over that body's contacts [N]."""
    inspector = None
    out: dict[str, np.ndarray] = {}

    def add(name, f):
        out[name] = out.get(name, np.zeros(3)) + np.asarray(f)

    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        a, b = plant.get_body(info.bodyA_index()), plant.get_body(info.bodyB_index())
        if obstacle_body.index() in (a.index(), b.index()):
            other = b if a.index() == obstacle_body.index() else a
            add(other.name(), info.contact_force())
    for i in range(contact_results.num_hydroelastic_contacts()):
        info = contact_results.hydroelastic_contact_info(i)
        if inspector is None:
            inspector = plant.EvalSceneGraphInspector(context_plant) if hasattr(
                plant, "EvalSceneGraphInspector") else None
        surface = info.contact_surface()
        ba = plant.GetBodyFromFrameId(inspector.GetFrameId(surface.id_M()))
        bb = plant.GetBodyFromFrameId(inspector.GetFrameId(surface.id_N()))
        if obstacle_body.index() in (ba.index(), bb.index()):
            other = bb if ba.index() == obstacle_body.index() else ba
            add(other.name(), info.F_Ac_W().translational())
    return {k: float(np.linalg.norm(v)) for k, v in out.items()}


def baseline_config():
    """The station configuration without this controller's contact fixes: the contact
    reflex disarmed (a 1 m deviation allowance) and no joint-deflection compensation."""
    import dataclasses

    from models.g1.config import load_station_config

    cfg = load_station_config()
    return dataclasses.replace(cfg, impedance=dataclasses.replace(
        cfg.impedance, reflex_max_deviation=1.0, compensate_deflection=False))


def diagnose(name: str, seed: int, gains: str | None = None, cfg=None) -> dict:
    from pydrake.systems.analysis import Simulator

    from diagrams.g1.pipeline import build_g1_pipeline, initialize_context
    from diagrams.g1.run import quiet_native_stdout
    from diagrams.g1.spec import G1RunSpec
    from models.g1.robot import arm_joint_names
    from scenarios.g1.outcomes import active_arms
    from scenarios.g1.schema import sample_instance

    spec = G1RunSpec(scenario=name, seed=seed, pin_label=True, perturb=("obstacle",),
                     gains=(gains,) if gains else None)
    scenario = spec.check()
    instance = sample_instance(scenario, seed)
    pipeline = build_g1_pipeline(instance, source=spec.parameter_source(scenario), camera=False, cfg=cfg)
    diagram, st = pipeline.diagram, pipeline.station
    plant, g1 = st.plant, st.g1
    side = active_arms(scenario)[0]
    station_sys = diagram.GetSubsystemByName(st.diagram.get_name())
    est = diagram.GetSubsystemByName(f"force_estimator_{side}")
    imp = diagram.GetSubsystemByName(f"impedance_{side}")
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    initialize_context(pipeline, root)
    plant_context = plant.GetMyContextFromRoot(root)
    # Arm actuators: index in the net-actuation vector, effort limit.
    arm_joints = arm_joint_names(side)
    actuators = []
    for k, a in enumerate(plant.GetJointActuatorIndices(g1)):
        act = plant.get_joint_actuator(a)
        if act.joint().name() in arm_joints:
            actuators.append((act.joint().name().removeprefix(f"{side}_").removesuffix("_joint"), k,
                              act.effort_limit()))
    reflex = diagram.GetSubsystemByName("contact_reflex") if diagram.HasSubsystemNamed("contact_reflex") else None
    cols = pipeline.telemetry_columns
    rec = {"t": [], "bodies": [], "F_est": [], "e": [], "des": [], "cmd": [], "act": [], "tau": []}
    dt = plant.time_step()
    n = int(round(scenario.duration / dt))
    with quiet_native_stdout():
        sim.Initialize()
        for k in range(1, n + 1):
            sim.AdvanceTo(k * dt)
            cr = station_sys.GetOutputPort("contact_results").Eval(station_sys.GetMyContextFromRoot(root))
            rec["t"].append(root.get_time())
            rec["bodies"].append(body_forces(plant, plant_context, cr, st.obstacle))
            rec["F_est"].append(est.get_F_ext_output_port().Eval(est.GetMyContextFromRoot(root)).copy())
            rec["e"].append(imp.GetOutputPort("e").Eval(imp.GetMyContextFromRoot(root)).copy())
            tel = diagram.GetOutputPort("telemetry").Eval(root)
            rec["des"].append([tel[cols.index(f"{side}_des_{a}")] for a in "xyz"])
            rec["cmd"].append([tel[cols.index(f"{side}_cmd_{a}")] for a in "xyz"])
            rec["act"].append([tel[cols.index(f"{side}_act_{a}")] for a in "xyz"])
            u = station_sys.GetOutputPort("net_actuation").Eval(station_sys.GetMyContextFromRoot(root))
            rec["tau"].append([u[i] for _, i, _ in actuators])
    names = sorted({b for d in rec["bodies"] for b in d})
    per_body = {b: np.array([d.get(b, 0.0) for d in rec["bodies"]]) for b in names}
    out = {
        "scenario": name, "seed": seed, "arm": side,
        "t": np.array(rec["t"]), "per_body": per_body,
        "F_est": np.array(rec["F_est"]), "e": np.array(rec["e"]),
        "des": np.array(rec["des"]), "cmd": np.array(rec["cmd"]), "act": np.array(rec["act"]),
        "tau": np.array(rec["tau"]), "joints": [a[0] for a in actuators],
        "effort": np.array([a[2] for a in actuators]),
        "obstacle_xyz": instance.perturbation.obstacle_world_xyz() if instance.perturbation else None,
    }
    if reflex is not None:
        out["reflex"] = reflex.event(reflex.GetMyContextFromRoot(root))
    return out


def summarize(d: dict) -> dict:
    total = sum(d["per_body"].values()) if d["per_body"] else np.zeros_like(d["t"])
    peaks = {b: float(v.max()) for b, v in d["per_body"].items() if v.max() > 0.5}
    t = d["t"]
    first = float(t[np.argmax(total > 0.5)]) if np.any(total > 0.5) else None
    F = np.linalg.norm(d["F_est"], axis=1)
    e = np.linalg.norm(d["e"], axis=1)
    track = np.linalg.norm(d["cmd"] - d["act"], axis=1)
    tau_frac = np.abs(d["tau"]) / d["effort"]
    return {
        "scenario": d["scenario"], "seed": d["seed"], "arm": d["arm"],
        "first_contact_s": first,
        "peak_total_on_obstacle_N": float(total.max()) if np.size(total) else 0.0,
        "peak_per_body_N": dict(sorted(peaks.items(), key=lambda kv: -kv[1])),
        "peak_estimate_N": float(F.max()), "peak_offset_cm": float(e.max() * 100),
        "peak_cmd_minus_act_cm": float(track.max() * 100),
        "peak_torque_fraction": {j: round(float(tau_frac[:, i].max()), 2) for i, j in enumerate(d["joints"])},
        "reflex": d.get("reflex"), "variant": d.get("variant"),
    }


def plot(d: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = d["t"]
    fig, ax = plt.subplots(4, 1, figsize=(7.5, 8.2), sharex=True)
    total = np.zeros_like(t)
    for b, v in sorted(d["per_body"].items(), key=lambda kv: -kv[1].max()):
        if v.max() > 0.5:
            ax[0].plot(t, v, lw=1, label=b.replace(f"{d['arm']}_", ""))
        total = total + v
    ax[0].plot(t, total, "k", lw=1.4, label="total (true)")
    ax[0].plot(t, np.linalg.norm(d["F_est"], axis=1), "r--", lw=1.2, label="|F_est| at the hand")
    ax[0].set_ylabel("force on obstacle [N]")
    ax[0].legend(fontsize=7, ncol=3, loc="upper left")
    for i, a in enumerate("xyz"):
        ax[1].plot(t, d["e"][:, i] * 100, lw=1, label=f"e_{a}")
    ax[1].set_ylabel("admittance offset e [cm]")
    ax[1].legend(fontsize=7, ncol=3)
    for i, (a, c) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        ax[2].plot(t, (d["cmd"][:, i] - d["des"][:, i]) * 100, c + "--", lw=1)
        ax[2].plot(t, (d["act"][:, i] - d["des"][:, i]) * 100, c, lw=1, label=a)
    ax[2].set_ylabel("hand minus desired [cm]\n(-- commanded, — actual)", fontsize=8)
    ax[2].legend(fontsize=7, ncol=3)
    frac = np.abs(d["tau"]) / d["effort"]
    for i, j in enumerate(d["joints"]):
        ax[3].plot(t, frac[:, i], lw=1, label=j)
    ax[3].axhline(1.0, color="k", lw=0.8)
    ax[3].set_ylabel("|τ| / effort limit")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(fontsize=6, ncol=4)
    r = d.get("reflex")
    title = f"{d['scenario']} seed {d['seed']}, obstacle, retrieved gains ({d['arm']} arm); {d.get('variant', '')}"
    if r:
        title += f"\nreflex at {r['time']:.2f} s, |F_est| {r['force']:.1f} N, {r['phase']}"
        for a in ax:
            a.axvline(r["time"], color="m", lw=0.8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=72)
    plt.close(fig)
    from PIL import Image

    # A small file for docs/img: 64-colour palette PNG.
    Image.open(path).convert("RGB").quantize(colors=64).save(path, optimize=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(AFFECTED))
    ap.add_argument("--seed-offset", type=int, default=0, help="seed = the scenario's seed + this (default 0)")
    ap.add_argument("--gains", help="pin K,D on every arm (default: retrieved)")
    ap.add_argument("--out", type=Path, default=Path("docs/img"), help="figure directory")
    ap.add_argument("--suffix", default="", help="appended to each figure's name")
    ap.add_argument("--baseline", action="store_true",
                    help="without the contact reflex and the joint-deflection compensation (the cause)")
    ap.add_argument("--json", type=Path, help="write the summaries here")
    args = ap.parse_args(argv)
    from scenarios.g1.schema import load_scenario

    results = []
    for name in [s for s in args.scenarios.split(",") if s]:
        seed = load_scenario(name).seed + args.seed_offset
        d = diagnose(name, seed, args.gains, cfg=baseline_config() if args.baseline else None)
        if args.baseline:
            d["variant"] = "baseline: no reflex, no deflection compensation"
        else:
            from models.g1.config import load_station_config
            d["variant"] = "with the reflex, deflection compensation " + (
                "on" if load_station_config().impedance.compensate_deflection else "off")
        plot(d, args.out / f"contact_{name.removeprefix('g1/')}{args.suffix}.png")
        s = summarize(d)
        results.append(s)
        print(json.dumps(s), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
