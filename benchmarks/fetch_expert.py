#!/usr/bin/env python3
"""Scripted-expert benchmark of the Fetch home station: strict / lenient / per-stage success
over N episodes of a split (default: 100 test episodes) and the real-time factor.

    python benchmarks/fetch_expert.py --episodes 100 [--split test] [--offset 0]
        [--scenario scenarios/fetch/pick_place.yaml] [--out out/bench_fetch] [--jobs 1]
    python benchmarks/fetch_expert.py --seeds 900052 900073   # just these episodes
    python benchmarks/fetch_expert.py --resume --compare OLD/report.json   # re-render, paired with OLD

Each episode is a fresh home (seeded), run through `app.py eval`'s runner (process pool,
or Ray with --ray). Prints a Markdown table (benchmarks/README.md quotes it) and writes the eval
report (one row per episode) to OUT/report.json and the table to OUT/table.md. Long:
about one minute of wall time per episode on one core; use --episodes to bound it.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from common.paths import REPO as ROOT


def table(rows: list[dict]) -> str:
    n = len(rows)
    if n == 0:
        return "no episodes"
    from common.stats import rate_of

    def flags(key):
        return [bool(r.get(key)) for r in rows]

    def stage(key):
        return [bool(r.get("stages", {}).get(key)) for r in rows]

    sim = sum(r.get("sim_time", 0.0) for r in rows)
    wall = sum(r["timing"].get("wall_time", 0.0) for r in rows)
    cpu = sum(r["timing"].get("cpu_time", 0.0) for r in rows)
    steps = sum(r.get("steps", 0) for r in rows) / n
    lines = [
        "| metric | value (k/n, Wilson 95 % interval) |", "| --- | --- |",
        f"| episodes | {n} |",
        f"| success (strict) | {rate_of(flags('success_strict'))} |",
        f"| success (lenient, 1.7 m) | {rate_of(flags('success_lenient'))} |",
        f"| stage: at object | {rate_of(stage('at_object'))} |",
        f"| stage: holding | {rate_of(stage('holding'))} |",
        f"| stage: at goal | {rate_of(stage('at_goal'))} |",
        f"| stage: placed | {rate_of(stage('placed'))} |",
        f"| dead loops | {sum(1 for r in rows if r.get('dead_loop'))} |",
        f"| crashed episodes | {sum(1 for r in rows if r.get('error') or r.get('runner_error'))} |",
        f"| mean decisions per episode | {steps:.1f} |",
        f"| mean simulated time per episode | {sim / n:.1f} s |",
        (f"| real-time factor (simulated / wall time) | {sim / wall:.2f} |" if wall > 0
         else "| real-time factor | n/a |"),
        (f"| real-time factor (simulated / CPU time, load independent) | {sim / cpu:.2f} |" if cpu > 0
         else "| real-time factor (CPU) | n/a |"),
    ]
    wall_rtf = [f for r in rows if (f := r["timing"].get("real_time_factor"))]
    cpu_rtf = [f for r in rows if (f := r["timing"].get("real_time_factor_cpu"))]
    if wall_rtf and cpu_rtf:
        lines.append(f"| real-time factor per episode, median (wall / CPU time) | {statistics.median(wall_rtf):.2f} / "
                     f"{statistics.median(cpu_rtf):.2f} |")
    return "\n".join(lines)


def paired_lines(rows: list[dict], other: list[dict], *, name: str = "the other report") -> list[str]:
    """Strict and lenient success of `rows` against `other` on the episode seeds both have
    (before vs after a change, or two agents): k/n of each and the exact McNemar p."""
    from common.stats import mcnemar, rate

    mine = {r.get("seed"): r for r in rows}
    theirs = {r.get("seed"): r for r in other}
    seeds = sorted(set(mine) & set(theirs), key=str)
    lines = [f"paired with {name} on {len(seeds)} common seeds (exact McNemar, two-sided):"]
    for key in ("success_strict", "success_lenient"):
        a = [bool(mine[s].get(key)) for s in seeds]
        b = [bool(theirs[s].get(key)) for s in seeds]
        m = mcnemar(a, b)
        lines.append(f"  {key}: this {rate(sum(a), len(a))}, other {rate(sum(b), len(b))}; "
                     f"{m.only_a} only here, {m.only_b} only there, p = {m.p_value:.2g}")
    return lines


def add_episode_options(ap: argparse.ArgumentParser, *, out: str) -> None:
    """The options of a benchmark over Fetch episodes (this one and owmm_episodes.py)."""
    from scenarios.fetch.homes import SPLIT_BASE

    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--split", default="test", choices=list(SPLIT_BASE))
    ap.add_argument("--offset", type=int, default=0, help="skip this many seeds of the split")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="run exactly these episode seeds (instead of --episodes / --split / --offset)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "fetch" / "pick_place.yaml"))
    ap.add_argument("--out", default=out, metavar="DIR")
    ap.add_argument("--jobs", type=int, default=1, help="parallel workers of app.py eval's runner")
    ap.add_argument("--ray", metavar="ADDRESS|local", help="run on Ray instead of the process pool")
    ap.add_argument("--resume", action="store_true", help="skip the episodes already in OUT/report.json")
    ap.add_argument("--compare", metavar="REPORT.json",
                    help="another eval report of the same seeds (before a change, another agent): "
                         "print the paired test")


def episode_seeds(args) -> list[int]:
    from scenarios.fetch.homes import split_seeds

    return args.seeds if args.seeds else split_seeds(args.split, args.episodes, offset=args.offset)


def run_episodes(args, specs: list[dict], *, script: str, argv, table_of) -> int:
    """Runs the specs on app.py eval's runner, writes OUT/report.json and OUT/table.md
    (`table_of(rows)`), prints the table and the wall time."""
    from common.evaluation import evaluate
    from diagrams.runs import describe, run_row

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    report = evaluate(specs, run_row, workers=args.jobs, engine="ray" if args.ray else "process",
                      ray_address=args.ray or "local", out=out / "report.json", resume=args.resume,
                      command=[script, *(argv if argv is not None else sys.argv[1:])], describe=describe)
    md = table_of(report["runs"])
    if getattr(args, "compare", None):
        from common.evaluation import load_report

        other = load_report(Path(args.compare))
        if not other:
            raise SystemExit(f"--compare: no report at {args.compare}")
        md += "\n\n" + "\n".join(paired_lines(report["runs"], other["runs"], name=args.compare))
    (out / "table.md").write_text(md + "\n")
    print(md)
    print(f"total wall time {time.time() - t0:.0f} s")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_episode_options(ap, out=str(ROOT / "out" / "bench_fetch"))
    args = ap.parse_args(argv)

    from diagrams.fetch.spec import FetchRunSpec

    specs = [FetchRunSpec(scenario=args.scenario, seed=seed, agent="expert").as_dict() for seed in episode_seeds(args)]
    return run_episodes(args, specs, script="benchmarks/fetch_expert.py", argv=argv, table_of=table)


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
