#!/usr/bin/env python3
"""Scripted-expert benchmark of the Fetch home station: strict / lenient / per-stage success
over N episodes of a split (default: 100 test episodes) and the real-time factor.

    python benchmarks/fetch_expert.py --episodes 100 [--split test] [--offset 0]
        [--scenario scenarios/fetch/pick_place.yaml] [--out out/bench_fetch] [--jobs 1]
    python benchmarks/fetch_expert.py --seeds 900052 900073   # just these episodes

Each episode is a fresh home (seeded). Prints a Markdown table (the README quotes it) and
writes per-episode summaries to OUT/episodes.jsonl and the table to OUT/table.md. Long:
about one minute of wall time per episode on one core; use --episodes to bound it.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from common.jsonio import dumps
from common.paths import REPO as ROOT


def run_one(seed: int, scenario_path: str) -> dict:
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import make_episode
    from scenarios.fetch.schema import load_scenario

    scenario = load_scenario(scenario_path)
    scenario.seed = seed
    if scenario.layout != "generated":
        raise SystemExit(f"{scenario_path}: the benchmark needs layout: generated")
    episode = make_episode(seed, num_objects=None if scenario.num_objects < 0 else scenario.num_objects)
    try:
        s = run_episode(episode=episode, scenario=scenario)
    except Exception as e:  # an episode that crashes counts as a failure, the benchmark goes on
        s = {"seed": seed, "success_strict": False, "success_lenient": False,
             "stages": {"at_object": False, "holding": False, "at_goal": False, "placed": False},
             "dead_loop": False, "steps": 0, "sim_time": 0.0, "wall_time": 0.0, "cpu_time": 0.0,
             "error": f"{type(e).__name__}: {e}"}
    s.pop("history", None)
    return s


def table(rows: list[dict]) -> str:
    n = len(rows)
    if n == 0:
        return "no episodes"
    rate = lambda key: sum(1 for r in rows if r[key]) / n
    stage = lambda key: sum(1 for r in rows if r["stages"][key]) / n
    sim = sum(r["sim_time"] for r in rows)
    wall = sum(r["wall_time"] for r in rows)
    cpu = sum(r.get("cpu_time", 0.0) for r in rows)
    steps = sum(r["steps"] for r in rows) / n
    lines = [
        "| metric | value |", "| --- | --- |",
        f"| episodes | {n} |",
        f"| success (strict) | {100 * rate('success_strict'):.1f} % |",
        f"| success (lenient, 1.7 m) | {100 * rate('success_lenient'):.1f} % |",
        f"| stage: at object | {100 * stage('at_object'):.1f} % |",
        f"| stage: holding | {100 * stage('holding'):.1f} % |",
        f"| stage: at goal | {100 * stage('at_goal'):.1f} % |",
        f"| stage: placed | {100 * stage('placed'):.1f} % |",
        f"| dead loops | {sum(1 for r in rows if r['dead_loop'])} |",
        f"| crashed episodes | {sum(1 for r in rows if r.get('error'))} |",
        f"| mean decisions per episode | {steps:.1f} |",
        f"| mean simulated time per episode | {sim / n:.1f} s |",
        f"| real-time factor (simulated / wall time) | {sim / wall:.2f} |" if wall > 0 else "| real-time factor | n/a |",
        f"| real-time factor (simulated / CPU time, load independent) | {sim / cpu:.2f} |" if cpu > 0 else "| real-time factor (CPU) | n/a |",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--split", default="test", choices=["train", "val", "test"])
    ap.add_argument("--offset", type=int, default=0, help="skip this many seeds of the split")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="run exactly these episode seeds (instead of --episodes / --split / --offset)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "fetch" / "pick_place.yaml"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_fetch"))
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes (the machine is shared: keep 1-2)")
    args = ap.parse_args(argv)

    from scenarios.fetch.homes import split_seeds

    seeds = args.seeds if args.seeds else split_seeds(args.split, args.episodes, offset=args.offset)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    t0 = time.time()
    with open(out / "episodes.jsonl", "w") as fh:
        if args.jobs > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                for r in pool.map(run_one, seeds, [args.scenario] * len(seeds)):
                    rows.append(r)
                    fh.write(dumps(r) + "\n"); fh.flush()
                    print(f"seed {r['seed']}: strict={r['success_strict']} steps={r['steps']} {r.get('error', '')}", flush=True)
        else:
            for seed in seeds:
                r = run_one(seed, args.scenario)
                rows.append(r)
                fh.write(dumps(r) + "\n"); fh.flush()
                print(f"seed {seed}: strict={r['success_strict']} lenient={r['success_lenient']} "
                      f"steps={r['steps']} sim={r['sim_time']:.1f}s wall={r['wall_time']:.1f}s "
                      f"cpu={r.get('cpu_time', 0):.1f}s {r.get('error', '')}",
                      flush=True)
    md = table(rows)
    (out / "table.md").write_text(md + "\n")
    print(md)
    print(f"total wall time {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
