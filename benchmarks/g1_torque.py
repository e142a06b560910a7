#!/usr/bin/env python3
"""The G1's two arm controllers side by side: the paper's impedance → differential IK →
joint PD (`--control position`) and the torque-level Cartesian impedance
(`--control torque`), same retrieved gains, same outcome checks, same scenes.

Every scene runs with its task label pinned to the ground truth (control, not perception)
under `nominal` (the plan matches the world) and `obstacle` (an unexpected compliant foam
block in the hand's path). Seeds: the scenario's seed + OFFSET + 0 .. N-1. Offset 0 is the
calibration range (the scenario's seed + 0..4: what the gains and the torque mode were
tuned on); the default offset 1000 is the evaluation range (benchmarks/README.md). All runs
go through `app.py eval`'s runner; the report is kept in --out (resumable with --resume).

    python benchmarks/g1_torque.py [--seeds 2] [--offset 1000] [--controls torque,position]
        [--conditions nominal,obstacle] [--scenarios g1/grasp_lift,...] [--workers 2]
        [--out out/bench/g1_torque.json] [--resume] [--tables-only]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.evaluation import evaluate, load_report, spec_key
from benchmarks.g1_control import failure, med
from diagrams.g1.spec import CONTROL_MODES, G1RunSpec
from diagrams.runs import describe, run_row
from scenarios.catalog import all_scenarios
from scenarios.g1.perturbation import OBSTACLE_NAME as OBSTACLE
from scenarios.g1.schema import load_scenario

CONDITIONS = {"nominal": [], "obstacle": ["obstacle"]}


def g1_scenes() -> list[str]:
    return [n for n in all_scenarios() if n.startswith("g1/")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="seeds per cell (default %(default)s)")
    ap.add_argument("--offset", type=int, default=1000,
                    help="first seed = the scenario's seed + OFFSET (default %(default)s: evaluation range)")
    ap.add_argument("--controls", default="torque,position", help="comma-separated, of " + ", ".join(CONTROL_MODES))
    ap.add_argument("--conditions", default="nominal,obstacle", help="comma-separated, of " + ", ".join(CONDITIONS))
    ap.add_argument("--scenarios", help="comma-separated subset, e.g. g1/grasp_lift,g1/wipe_table")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("out/bench/g1_torque.json"), help="the eval report")
    ap.add_argument("--resume", action="store_true", help="skip the runs already in --out")
    ap.add_argument("--tables-only", action="store_true", help="print the tables from --out without running")
    args = ap.parse_args(argv)
    controls = [c for c in args.controls.split(",") if c]
    conditions = [c for c in args.conditions.split(",") if c]
    for given, known, flag in ((controls, CONTROL_MODES, "--controls"), (conditions, CONDITIONS, "--conditions")):
        unknown = [c for c in given if c not in known]
        if unknown:
            raise SystemExit(f"{flag}: unknown {', '.join(unknown)}; known: {', '.join(known)}")
    names = g1_scenes()
    if args.scenarios:
        names = [n for n in names if n in args.scenarios.split(",")]

    specs, cell = [], {}
    for condition in conditions:
        for name in names:
            scenario = load_scenario(name)
            for control in controls:
                for k in range(args.seeds):
                    spec = G1RunSpec(scenario=name, seed=scenario.seed + args.offset + k, pin_label=True,
                                     control=control, perturb=CONDITIONS[condition]).as_dict()
                    specs.append(spec)
                    cell.setdefault((name, control, condition), []).append(spec_key(spec))
    print(f"{len(specs)} runs: {len(names)} scenes x {len(controls)} controls x {len(conditions)} conditions x "
          f"{args.seeds} seeds (scenario seed + {args.offset}..)", flush=True)
    if args.tables_only:
        report = load_report(args.out)
        if not report:
            raise SystemExit(f"--tables-only: no report at {args.out}")
    else:
        report = evaluate(specs, run_row, workers=args.workers, out=args.out, resume=args.resume,
                          command=["benchmarks/g1_torque.py", *(argv if argv is not None else sys.argv[1:])],
                          describe=describe)
    runs = {spec_key(r["spec"]): r for r in report["runs"]}

    def rows_of(name, control, condition):
        return [runs[k] for k in cell[(name, control, condition)] if k in runs]

    print("\nchecks met · median peak contact force at the hand [N] (obstacle: median peak force on the "
          "obstacle [N]) · median real-time factor\n")
    print("| scene | condition | " + " | ".join(controls) + " |")
    print("|---|---|" + "---|" * len(controls))
    totals = {(c, d): [0, 0] for c in controls for d in conditions}
    notes = []
    for name in names:
        for condition in conditions:
            cells = []
            for control in controls:
                rs = rows_of(name, control, condition)
                if not rs:
                    cells.append("-")
                    continue
                n_ok = sum(bool(r.get("success")) for r in rs)
                totals[(control, condition)][0] += n_ok
                totals[(control, condition)][1] += len(rs)
                force = (med(r.get("object_peak_forces", {}).get(OBSTACLE) for r in rs) if condition == "obstacle"
                         else med(r.get("max_contact_force") for r in rs))
                rtf = med(r.get("timing", {}).get("real_time_factor", r.get("real_time_factor")) for r in rs)
                cells.append(f"{n_ok}/{len(rs)} · {force:.1f} · {rtf:.2f}")
                notes += [f"{name} {condition} {control} seed {r['seed']}: {failure(r)}" for r in rs if failure(r)]
            print(f"| {name.removeprefix('g1/')} | {condition} | " + " | ".join(cells) + " |")
    print("\n| condition | " + " | ".join(controls) + " |")
    print("|---|" + "---|" * len(controls))
    for condition in conditions:
        print(f"| {condition} | " + " | ".join(f"{totals[(c, condition)][0]}/{totals[(c, condition)][1]}"
                                               for c in controls) + " |")
    for note in notes:
        print("failed:", note)
    print(f"\n{len(report['runs'])} runs in {report['wall_time'] / 60:.1f} min on {report['engine']} x "
          f"{report['workers']}; report {args.out}")
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
