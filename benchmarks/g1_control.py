#!/usr/bin/env python3
"""The HumanoidVLM control table on the simulated G1, and what variable impedance buys when
the plan is wrong.

Every scene runs with its task label pinned to the ground truth (this evaluates control,
not perception) under three gain settings on the active arms:
  retrieved  the database's gains for the task (what the paper's pipeline uses)
  stiff      one fixed hand-tuned K, D for every task (--stiff, default K = 10, D = 3)
  soft       one fixed compliant K, D for every task (--soft, default K = 1, D = 0.5)
and five conditions the controller does not know about (scenarios/g1 `perturbation`):
  nominal    the plan matches the world
  height     the table and everything on it 2 cm higher (seeds k = 0, 2, 4) or 2 cm lower
             (k = 1, 3) than the plan assumes (`higher`, `lower`: one sign only)
  shifted    the task objects 3 cm away from where the plan reaches (seeded direction)
  obstacle   an unexpected compliant foam block in the hand's path
Seeds: the scenario's seed + OFFSET + 0 .. N-1 (randomized placement, arm pose, camera,
light). The default OFFSET, EVAL_SEED_OFFSET = 1000, is the reserved evaluation range,
disjoint from the seeds `app.py calibrate` tunes on and the controller is developed on
(the scenario's seed + 0 .. 4: `--seed-offset 0`).
All runs go through `app.py eval`'s runner (process pool or Ray); the eval report is
kept in --out (resumable with --resume).

    python benchmarks/g1_control.py [--control position|torque] [--seeds 5] [--seed-offset 1000]
        [--settings retrieved,stiff,soft]
        [--workers 2] [--ray local] [--conditions nominal,higher] [--out out/bench/g1_control.json] [--resume]
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from common.evaluation import evaluate, load_report, spec_key
from common.stats import interval, mcnemar, rate
from diagrams.g1.spec import CONTROL_MODES, G1RunSpec
from diagrams.runs import describe, run_row
from scenarios.g1.outcomes import active_arms
from scenarios.g1.perturbation import OBSTACLE_NAME as OBSTACLE
from scenarios.g1.schema import load_scenario

# (task, scenario, arm, paper Kz, paper Dz): the paper's six representative rows, then ours.
ROWS = [
    ("follow surface", "g1/follow_surface", "right", 3.0, 2.0),
    ("apply pressure", "g1/apply_pressure", "right", 5.0, 3.0),
    ("dual placement", "g1/dual_placement", "right", 2.0, 1.0),
    ("dual placement", "g1/dual_placement", "left", 6.0, 1.5),
    ("tool interaction", "g1/tool_interaction", "right", 2.0, 1.5),
    ("grasp from table", "g1/grasp_lift", "right", 4.0, 1.5),
    ("wipe table", "g1/wipe_table", "right", None, None),
    ("lift paper cup", "g1/lift_paper_cup", "left", None, None),
    ("pick tomato", "g1/pick_tomato", "right", None, None),
    ("lift plush toy", "g1/lift_plush_toy", "left", None, None),
]
# condition -> the --perturb options of the k-th seed of a cell.
CONDITIONS = {
    "nominal": lambda k: [],
    # +2 cm on seeds k = 0, 2, 4, -2 cm on k = 1, 3 (one condition: both signs, fewer runs)
    "height": lambda k: [f"height={0.02 if k % 2 == 0 else -0.02}"],
    "higher": lambda k: ["height=0.02"],
    "lower": lambda k: ["height=-0.02"],
    "shifted": lambda k: ["shift=0.03"],
    "obstacle": lambda k: ["obstacle"],
}
DEFAULT_CONDITIONS = "nominal,height,shifted,obstacle"
SETTINGS = ("retrieved", "stiff", "soft")
# The evaluation seeds start here (scenario seed + EVAL_SEED_OFFSET + k); calibration and
# development use the scenario's seed + 0 .. 4.
EVAL_SEED_OFFSET = 1000


def fixed(K: float, D: float, arms: list[str]) -> list[str]:
    return [f"{side}:{K:g},{D:g}" for side in arms]


def med(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def failure(row: dict) -> str:
    if row.get("runner_error"):
        return row["runner_error"]
    if row.get("status") != "ok":
        return row.get("error", "run failed")
    return "; ".join(f"{c.get('object') or c.get('arm')}: {c['reason']}" for c in row.get("outcomes", [])
                     if not c["passed"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds per cell (default %(default)s)")
    ap.add_argument("--seed-offset", type=int, default=EVAL_SEED_OFFSET,
                    help="seeds are the scenario's seed + this + 0..N-1 (default %(default)s, the evaluation "
                         "range; 0 gives the calibration seeds)")
    ap.add_argument("--control", default="position", choices=CONTROL_MODES,
                    help="the arm controller (app.py run --control; default %(default)s)")
    ap.add_argument("--settings", default=",".join(SETTINGS), help="comma-separated subset of " + ", ".join(SETTINGS))
    ap.add_argument("--stiff", default="10,3", help="K,D of the stiff fixed setting (default %(default)s)")
    ap.add_argument("--soft", default="1,0.5", help="K,D of the soft fixed setting (default %(default)s)")
    ap.add_argument("--conditions", default=DEFAULT_CONDITIONS,
                    help="comma-separated, of " + ", ".join(CONDITIONS) + " (default %(default)s)")
    ap.add_argument("--scenarios", help="comma-separated subset, e.g. g1/grasp_lift,g1/wipe_table")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ray", metavar="ADDRESS|local")
    ap.add_argument("--out", type=Path, default=Path("out/bench/g1_control.json"), help="the eval report")
    ap.add_argument("--resume", action="store_true", help="skip the runs already in --out")
    ap.add_argument("--tables-only", action="store_true", help="print the tables from --out without running")
    args = ap.parse_args(argv)
    stiff = tuple(float(x) for x in args.stiff.split(","))
    soft = tuple(float(x) for x in args.soft.split(","))
    conditions = [c for c in args.conditions.split(",") if c]
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        raise SystemExit(f"--conditions: unknown {', '.join(unknown)}; known: {', '.join(CONDITIONS)}")
    settings = [x for x in args.settings.split(",") if x]
    if any(x not in SETTINGS for x in settings):
        raise SystemExit(f"--settings: known: {', '.join(SETTINGS)}")
    names = list(dict.fromkeys(n for _, n, *_ in ROWS))
    if args.scenarios:
        names = [n for n in names if n in args.scenarios.split(",")]

    # Condition by condition (an interrupted batch, resumed or not, has whole conditions first).
    specs, cell = [], {}
    for condition in conditions:
        for name in names:
            scenario = load_scenario(name)
            arms = active_arms(scenario)
            for setting in settings:
                gains = {"retrieved": None, "stiff": fixed(*stiff, arms), "soft": fixed(*soft, arms)}[setting]
                for k in range(args.seeds):
                    spec = G1RunSpec(scenario=name, seed=scenario.seed + args.seed_offset + k, pin_label=True,
                                     gains=gains, perturb=CONDITIONS[condition](k),
                                     control=args.control).as_dict()
                    specs.append(spec)
                    cell.setdefault((name, setting, condition), []).append(spec_key(spec))
    print(f"control: {args.control}; "
          f"{len(specs)} runs: {len(names)} scenes x {len(settings)} settings x {len(conditions)} conditions x "
          f"{args.seeds} seeds (scenario seed + {args.seed_offset} + 0..{args.seeds - 1}); "
          f"stiff K={stiff[0]:g} D={stiff[1]:g}, soft K={soft[0]:g} D={soft[1]:g}", flush=True)
    if args.tables_only:
        report = load_report(args.out)
        if not report:
            raise SystemExit(f"--tables-only: no report at {args.out}")
    else:
        report = evaluate(specs, run_row, workers=args.workers, engine="ray" if args.ray else "process",
                          ray_address=args.ray or "local", out=args.out, resume=args.resume,
                          command=["benchmarks/g1_control.py", *(argv if argv is not None else sys.argv[1:])],
                          describe=describe)
    runs = {spec_key(r["spec"]): r for r in report["runs"]}
    missing = sum(1 for keys in cell.values() for k in keys if k not in runs)
    if missing:
        print(f"note: {missing} of {len(specs)} runs are not in {args.out} (cells show the runs present)")

    def rows_of(name, setting, condition):
        return [runs[k] for k in cell.get((name, setting, condition), []) if k in runs]

    def ok(rs):
        return f"{sum(bool(r.get('success')) for r in rs)}/{len(rs)}"

    def arm_med(rs, arm, key):
        return med(r.get("arms", {}).get(arm, {}).get(key) for r in rs)

    if "nominal" in conditions:
        print("\n### Nominal (the paper's table)\n")
        print("| task (arm) | Kz / Dz (paper) | mean \\|z err\\| [cm] | max \\|z err\\| [cm] "
              "| max virtual normal force [N] "
              "| true peak contact normal force [N] | corr(virtual, true) | checks met | "
              f"stiff K={stiff[0]:g}, D={stiff[1]:g} | soft K={soft[0]:g}, D={soft[1]:g} |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for task, name, arm, kz, dz in ROWS:
            if name not in names:
                continue
            rs = rows_of(name, "retrieved", "nominal")
            if not rs:
                continue
            cp = rs[0].get("control_parameters", {}).get(arm, {})
            K, D = (cp.get("K") or [float("nan")] * 3)[2], (cp.get("D") or [float("nan")] * 3)[2]
            paper = f"{K:g} / {D:g}" + (f" ({kz:g} / {dz:g})" if kz is not None else " (ours)")
            extra = []
            for setting in ("stiff", "soft"):
                b = rows_of(name, setting, "nominal")
                if not b:
                    extra.append("-")
                    continue
                bad = next((f"seed {r['seed']}: {failure(r)}" for r in b if failure(r)), "")
                extra.append(f"{ok(b)}"
                             + (f": {bad}" if bad else f" (peak {arm_med(b, arm, 'max_contact_force'):.1f} N)"))
            print(f"| {task} ({arm[0].upper()}) | {paper} | {arm_med(rs, arm, 'mean_abs_z_err') * 100:.2f} | "
                  f"{arm_med(rs, arm, 'max_abs_z_err') * 100:.2f} | {arm_med(rs, arm, 'max_virtual_force'):.2f} | "
                  f"{arm_med(rs, arm, 'max_contact_force'):.2f} | {arm_med(rs, arm, 'force_correlation'):.2f} | "
                  f"{ok(rs)} | {extra[0]} | {extra[1]} |")

    print("\n### Under model error (the plan is wrong): checks met · median peak true contact force at the "
          "hand [N] · median peak virtual force [N] (obstacle: its peak single-contact force, median and max "
          "over the seeds; reflex: runs whose contact reflex latched)\n")
    print("| task | condition | " + " | ".join(SETTINGS) + " |")
    print("|---|---|" + "---|" * len(SETTINGS))
    totals = {(s, c): [0, 0] for s in SETTINGS for c in conditions}
    counts_seen = set()
    for name in names:
        arm = active_arms(load_scenario(name))[0]
        for condition in conditions:
            cells = []
            for setting in SETTINGS:
                rs = rows_of(name, setting, condition)
                if not rs:
                    cells.append("-")
                    continue
                n_ok = sum(bool(r.get("success")) for r in rs)
                totals[(setting, condition)][0] += n_ok
                totals[(setting, condition)][1] += len(rs)
                counts_seen.add((n_ok, len(rs)))
                text = (f"{n_ok}/{len(rs)} · {arm_med(rs, arm, 'max_contact_force'):.1f} · "
                        f"{arm_med(rs, arm, 'max_virtual_force'):.1f}")
                if condition == "obstacle":
                    on = [r.get('object_peak_forces', {}).get(OBSTACLE) for r in rs]
                    peak = max((v for v in on if v is not None), default=float('nan'))
                    text += f" (on the obstacle {med(on):.1f}, max {peak:.1f})"
                n_reflex = sum(bool(r.get("reflex")) for r in rs)
                if n_reflex:
                    text += f" reflex {n_reflex}/{len(rs)}"
                cells.append(text)
            print(f"| {name.removeprefix('g1/')} | {condition} | " + " | ".join(cells) + " |")
    if counts_seen:
        print("\nWilson 95 % intervals of the cells' counts: "
              + ", ".join(f"{k}/{n} {interval(k, n)}"
                          for k, n in sorted(counts_seen, key=lambda c: (c[1], -c[0]))) + ".")
    print("\n| condition | " + " | ".join(SETTINGS) + " |")
    print("|---|" + "---|" * len(SETTINGS))
    for condition in conditions:
        print(f"| {condition} | " + " | ".join(rate(*totals[(s, condition)]) for s in SETTINGS) + " |")
    print("| all | " + " | ".join(rate(sum(totals[(s, c)][0] for c in conditions),
                                      sum(totals[(s, c)][1] for c in conditions))
                                 for s in SETTINGS) + " |")

    def paired(a: str, b: str, condition_list) -> str:
        """McNemar on the runs of settings a and b on the same scene, condition and seed."""
        xa, xb = [], []
        for name in names:
            for condition in condition_list:
                for ka, kb in zip(cell.get((name, a, condition), []), cell.get((name, b, condition), [])):
                    if ka in runs and kb in runs:
                        xa.append(bool(runs[ka].get("success")))
                        xb.append(bool(runs[kb].get("success")))
        m = mcnemar(xa, xb)
        return f"{len(xa)} pairs, {m.only_a} only {a}, {m.only_b} only {b}: p = {m.p_value:.2g}"

    print("\nPaired on the same scene, condition and seed (exact McNemar test, two-sided):")
    for condition in [*conditions, "all"]:
        cs = conditions if condition == "all" else [condition]
        print(f"- {condition}: retrieved vs stiff {paired('retrieved', 'stiff', cs)}; "
              f"retrieved vs soft {paired('retrieved', 'soft', cs)}")
    print("\n| condition | " + " | ".join(f"{s}: median real-time factor" for s in SETTINGS) + " |")
    print("|---|" + "---|" * len(SETTINGS))
    for condition in conditions:
        print(f"| {condition} | " + " | ".join(
            format(med(r.get('timing', {}).get('real_time_factor', r.get('real_time_factor'))
                       for n in names for r in rows_of(n, s, condition)), ".2f")
            for s in SETTINGS) + " |")
    failures = [(r["scenario"], r["seed"], failure(r)) for r in report["runs"] if r.get("runner_error")]
    for name, seed, why in failures:
        print(f"note: {name} seed {seed} raised: {why}")
    print(f"\n{len(report['runs'])} runs in {report['wall_time'] / 60:.1f} min on {report['engine']} x "
          f"{report['workers']}; report {args.out}")
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
