#!/usr/bin/env python3
"""Real-time factor of every G1 scenario with contact and the head camera on (no
Meshcat recording), median of --repeats runs. Goal: >= 2 on the 2-core project machine.

Each run is the control pipeline the scene is meant for: the scene's ground-truth task
label → retrieval → the database's K, D and gripper angle (perception is left out: it
runs once, in the initialization event, outside the timed simulation). Repeat k uses
seed scenario.seed + k, and the table also gives how many of those runs met the scene's
outcome checks, so a faster setting that breaks the physics shows up here.

    python benchmarks/g1_station.py [--repeats 3] [--time-step S] [--out FILE.json] [SCENARIO ...]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
from pathlib import Path

from common.jsonio import write_json
from common.stats import rate
from diagrams.g1.pipeline import ParameterSource
from diagrams.g1.run import run_instance
from models.g1.config import load_station_config
from scenarios.g1.schema import list_scenarios, load_scenario, sample_instance


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--time-step", type=float, help="plant time step [s] (default: models/g1/g1_station.yaml)")
    parser.add_argument("--out", type=Path)
    parser.add_argument("scenarios", nargs="*", help="default: all g1 scenarios")
    args = parser.parse_args()
    cfg = load_station_config()
    if args.time_step:
        cfg.plant.time_step = args.time_step  # a fresh config, changed in place
    rows = []
    print(f"plant step {cfg.plant.time_step * 1e3:.0f} ms, camera {cfg.camera.width}x"
          f"{cfg.camera.height} at {cfg.camera.fps:g} Hz, {os.cpu_count()} cores, "
          f"{platform.processor() or platform.machine()}")
    print(f"| scenario | sim time [s] | wall time [s] (median of {args.repeats}) "
          f"| real-time factor (median) | min | max "
          f"| outcome checks met |")
    print("|---|---|---|---|---|---|---|")
    for name in args.scenarios or list_scenarios():
        scenario = load_scenario(name)
        rtfs, walls, successes = [], [], 0
        source = ParameterSource(label=scenario.ground_truth.task_label)
        for k in range(args.repeats):
            summary = run_instance(sample_instance(scenario, scenario.seed + k), name=name, source=source,
                                   cfg=cfg).summary
            if summary["status"] != "ok":
                print(f"{name}: {summary['status']} {summary.get('error', '')}", file=sys.stderr)
                return 1
            rtfs.append(summary["real_time_factor"])
            walls.append(summary["wall_time"])
            successes += bool(summary["success"])
        row = {"scenario": name, "sim_time": scenario.duration, "wall_time_median": statistics.median(walls),
               "real_time_factor_median": statistics.median(rtfs), "real_time_factor_min": min(rtfs),
               "real_time_factor_max": max(rtfs), "success": successes / args.repeats}
        rows.append(row)
        print(f"| {name} | {row['sim_time']:.1f} | {row['wall_time_median']:.2f} | "
              f"{row['real_time_factor_median']:.2f} | {row['real_time_factor_min']:.2f} | "
              f"{row['real_time_factor_max']:.2f} | {rate(successes, args.repeats)} |", flush=True)
    overall = statistics.median(r["real_time_factor_median"] for r in rows)
    worst = min(r["real_time_factor_median"] for r in rows)
    print(f"median over scenarios: {overall:.2f} (goal >= 2); slowest scenario {worst:.2f}")
    if args.out:
        write_json(args.out, {"time_step": cfg.plant.time_step, "rows": rows,
                              "median_real_time_factor": overall})
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
