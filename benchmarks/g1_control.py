#!/usr/bin/env python3
"""The HumanoidVLM control table on the simulated G1, against a fixed-gain baseline.

For each scene the task label is pinned to the scene's ground-truth label (this table
evaluates control, not perception), retrieval picks K, D and the gripper angle from the
databases, and the run is measured from the plant. Each row runs twice: with the task's
validated gains (`success`) and with one fixed hand-tuned K, D shared by all tasks on the
active arms, same gripper angle (`baseline_success`).

    python benchmarks/g1_control.py [--seeds 1] [--baseline 10,3] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import replace
from pathlib import Path

from common.jsonio import write_json
from diagrams.g1.run import run_instance
from diagrams.g1.pipeline import ParameterSource
from scenarios.g1.outcomes import active_arms
from scenarios.g1.schema import load_scenario, sample_instance

# The paper's six representative rows (Kz [its N/m scale], Dz [its N s/m scale]); its
# abstract summarises the z tracking errors as "typically within 1-3.5 cm".
PAPER_ROWS = [
    ("follow surface", "g1/follow_surface", "right", 3.0, 2.0),
    ("apply pressure", "g1/apply_pressure", "right", 5.0, 3.0),
    ("dual placement", "g1/dual_placement", "right", 2.0, 1.0),
    ("dual placement", "g1/dual_placement", "left", 6.0, 1.5),
    ("tool interaction", "g1/tool_interaction", "right", 2.0, 1.5),
    ("grasp from table", "g1/grasp_lift", "right", 4.0, 1.5),
]
# Our three further scenes (not in the paper's table).
EXTRA_ROWS = [
    ("wipe table", "g1/wipe_table", "right"),
    ("lift paper cup", "g1/lift_paper_cup", "left"),
    ("pick tomato", "g1/pick_tomato", "right"),
    ("lift plush toy", "g1/lift_plush_toy", "left"),
]


def fixed_gains(K: float, D: float, arms: list[str]):
    def pins(p):
        for side in arms:
            arm = replace(p.arm(side), K=(K, K, K), D=(D, D, D))
            p = replace(p, **{side: arm})
        return replace(p, note=p.note + f"; baseline K={K} D={D} on {', '.join(arms)}")
    return pins


def run(name: str, seed: int, source: ParameterSource) -> dict:
    scenario = load_scenario(name)
    return run_instance(sample_instance(scenario, seed), source=source, name=name).summary


def failure(summary: dict) -> str:
    if summary["status"] != "ok":
        return summary.get("error", "run failed")
    return "; ".join(f"{c.get('object') or c.get('arm')}: {c['reason']}" for c in summary["outcomes"] if not c["passed"])


def first_failure(runs: list[dict]) -> str:
    """The reason of the first failed run (seed order), with its seed; "" if all passed."""
    for r in runs:
        reason = failure(r)
        if reason:
            return f"seed {r['seed']}: {reason}"
    return ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1, help="seeds per row (the scenario's seed, then +1, ...)")
    parser.add_argument("--baseline", default="10,3", help="fixed K,D (paper scale) of the baseline")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    K_b, D_b = (float(x) for x in args.baseline.split(","))

    cache: dict = {}

    def summaries(name: str, baseline: bool) -> list[dict]:
        key = (name, baseline)
        if key not in cache:
            scenario = load_scenario(name)
            label = scenario.ground_truth.task_label
            pins = fixed_gains(K_b, D_b, active_arms(scenario)) if baseline else None
            cache[key] = [run(name, scenario.seed + k, ParameterSource(label=label, pins=pins))
                          for k in range(args.seeds)]
        return cache[key]

    rows = []
    table = [(t, n, a, kz, dz, "paper") for t, n, a, kz, dz in PAPER_ROWS] + \
            [(t, n, a, None, None, "ours") for t, n, a in EXTRA_ROWS]
    print(f"baseline: K = {K_b:g}, D = {D_b:g} (paper scale) on every task; seeds per row: {args.seeds}")
    print("| task | arm | Kz | Dz | paper Kz/Dz | mean abs z err [cm] | max abs z err [cm] | max virtual normal force [N] "
          "| true peak contact normal force [N] | corr(virtual, true) | success | baseline max contact [N] "
          "| baseline_success | baseline failure |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for task, name, arm, kz_paper, dz_paper, origin in table:
        ours = summaries(name, False)
        base = summaries(name, True)
        cp = ours[0]["control_parameters"][arm]
        med = lambda runs, key: statistics.median(r["arms"][arm][key] for r in runs)  # noqa: E731
        row = {
            "task": task, "scenario": name, "arm": arm, "origin": origin,
            "Kz": cp["K"][2], "Dz": cp["D"][2], "paper_Kz": kz_paper, "paper_Dz": dz_paper,
            "mean_abs_z_err": med(ours, "mean_abs_z_err"), "max_abs_z_err": med(ours, "max_abs_z_err"),
            "max_virtual_force": med(ours, "max_virtual_force"), "max_contact_force": med(ours, "max_contact_force"),
            "force_correlation": med(ours, "force_correlation"),
            "success": sum(r["success"] for r in ours) / len(ours),
            "baseline_K": K_b, "baseline_D": D_b,
            "baseline_max_contact_force": med(base, "max_contact_force"),
            "baseline_max_virtual_force": med(base, "max_virtual_force"),
            "baseline_success": sum(r["success"] for r in base) / len(base),
            "failure": first_failure(ours), "baseline_failure": first_failure(base),
        }
        rows.append(row)
        paper = f"{kz_paper:g}/{dz_paper:g}" if kz_paper is not None else "-"
        print(f"| {task} | {arm[0].upper()} | {row['Kz']:g} | {row['Dz']:g} | {paper} | {row['mean_abs_z_err'] * 100:.2f} | "
              f"{row['max_abs_z_err'] * 100:.2f} | {row['max_virtual_force']:.2f} | {row['max_contact_force']:.2f} | "
              f"{row['force_correlation']:.2f} | {row['success']:.0%} | {row['baseline_max_contact_force']:.2f} | "
              f"{row['baseline_success']:.0%} | {row['baseline_failure'] or '-'} |", flush=True)
    for r in rows:
        if r["failure"]:
            print(f"note: {r['task']} ({r['arm']}) with validated gains failed: {r['failure']}")
    if args.out:
        write_json(args.out, {"baseline": {"K": K_b, "D": D_b}, "seeds": args.seeds, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
