#!/usr/bin/env python3
"""Throughput of `app.py eval`'s runner on this machine: the same batch of runs on the
process pool with 1 and 2 workers and on a local Ray instance with 2 workers; runs per
minute, the speed-up of 2 workers over 1, Ray's overhead against the process pool, and a
check that every engine gives the same rows (everything but timing).

    python benchmarks/eval_scaling.py [--scenario g1/grasp_lift] [--runs 8] [--repeats 1]
        [--engines process:1,process:2,ray:2] [--out out/bench/eval_scaling]

Each batch starts from scratch (new workers: their first run pays for loading the
retrieval model and building the first plant), as a user's batch does. The machine has 2
cores; run it while nothing else is busy. With --repeats R each engine runs R times and
the median is reported.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from common.evaluation import comparable, evaluate
from diagrams.fetch.spec import FetchRunSpec
from diagrams.g1.spec import G1RunSpec
from diagrams.runs import describe, run_row
from scenarios.catalog import resolve


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="g1/grasp_lift", help="g1/NAME (label pinned) or fetch/NAME (expert)")
    ap.add_argument("--runs", type=int, default=8, help="seeds in the batch (the scenario's seed + 0..N-1)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--engines", default="process:1,process:2,ray:2")
    ap.add_argument("--out", type=Path, default=Path("out/bench/eval_scaling"))
    args = ap.parse_args(argv)
    ref = resolve(args.scenario)
    if ref.robot == "g1":
        from scenarios.g1.schema import load_scenario_file
        seed0 = load_scenario_file(ref.path).seed
        specs = [G1RunSpec(scenario=args.scenario, seed=seed0 + k, pin_label=True).as_dict() for k in range(args.runs)]
    else:
        from scenarios.fetch.homes import split_seeds
        specs = [FetchRunSpec(scenario=args.scenario, seed=s, agent="expert").as_dict()
                 for s in split_seeds("test", args.runs)]
    engines = [(e.split(":")[0], int(e.split(":")[1])) for e in args.engines.split(",")]
    minutes, rows = {}, {}
    for engine, workers in engines:
        times = []
        for r in range(args.repeats):
            out = args.out / f"{engine}_{workers}_{r}.json"
            out.unlink(missing_ok=True)
            report = evaluate(specs, run_row, workers=workers, engine=engine, out=out, describe=describe,
                              command=["benchmarks/eval_scaling.py", *(argv if argv is not None else sys.argv[1:])])
            times.append(report["wall_time"] / 60)
            rows[(engine, workers)] = [comparable(x) for x in report["runs"]]
            print(f"{engine} x {workers}: {len(specs)} runs in {report['wall_time']:.0f} s", flush=True)
        minutes[(engine, workers)] = statistics.median(times)
    print(f"\n{args.scenario}, {len(specs)} runs per batch, median of {args.repeats}\n")
    print("| engine | workers | wall time [s] | runs per minute | vs process x 1 |")
    print("|---|---|---|---|---|")
    base = minutes.get(("process", 1))
    for (engine, workers), m in minutes.items():
        ratio = f"{base / m:.2f}x" if base else "-"
        print(f"| {engine} | {workers} | {m * 60:.0f} | {len(specs) / m:.2f} | {ratio} |")
    if ("process", 2) in minutes and ("ray", 2) in minutes:
        over = minutes[("ray", 2)] / minutes[("process", 2)] - 1
        print(f"\nRay's overhead against the process pool (2 workers): {over * 100:+.0f} % wall time")
    reference = next(iter(rows.values()))
    same = all(r == reference for r in rows.values())
    print(f"rows identical on every engine (all fields but timing): {same}")
    return 0 if same else 1


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
