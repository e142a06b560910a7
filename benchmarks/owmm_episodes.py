#!/usr/bin/env python3
"""OWMM-Agent's closed-loop metrics of a Fetch agent: strict / lenient / per-stage episode
success, dead loops and speed over N unseen episodes of a split (default: 100 test episodes).

    python benchmarks/owmm_episodes.py --agent embedded[:WEIGHTS] [--episodes 100] [--split test]
        [--offset 0] [--scenario scenarios/fetch/pick_place.yaml] [--max-steps N]
        [--out out/bench_owmm_episodes] [--jobs 1] [--ray ADDRESS|local] [--resume]
    python benchmarks/owmm_episodes.py --agent hf:DIR --seeds 900052 900073   # just these episodes

Each episode is a fresh home (seeded) with the agent deciding (`FetchRunSpec(..., agent=SPEC)`),
run through `app.py eval`'s runner (process pool, or Ray with --ray). Prints a Markdown table
(benchmarks/fetch_expert.py's, plus the seconds per decision and the paper's OWMM-VLM-38B
figures as a reference line) and writes the eval report (one row per episode) to
OUT/report.json and the table to OUT/table.md.

Episodes whose agent did not answer (`agent_unavailable`: an `openai:` server still failing
after its retries, vlm/fetch/openai_agent.py) are not scored: the table's rates, stages and
times are over the other episodes, and a line counts the unavailable ones.

Seconds per decision: the agent's `decide` wall time (`timing.seconds_per_decision` of each
row, which systems/fetch/agent.py measures around the policy call), weighted by decisions.
Rows without it (reports written before the agent timed `decide`) fall back to the episode's
simulation wall time over its decisions, a measure of the whole loop, not of the model (the
table says which). benchmarks/owmm_steps.py measures `decide` alone on held-out samples.
"""
from __future__ import annotations

import argparse
import sys

from common.paths import REPO as ROOT

# OWMM-VLM-38B in the OWMM-Agent paper (Chen et al., 2025): episodic full-task success.
REFERENCE = {"name": "OWMM-VLM-38B (paper)", "success_strict": 0.219, "success_lenient": 0.515, "dead_loops": 0}


def seconds_per_decision(rows: list[dict]) -> tuple[float | None, str]:
    """(seconds, what was measured): the agent's own decide time when every row has it
    (timing.seconds_per_decision, weighted by decisions), else the simulation wall time over
    the decisions, summed over the episodes (None without decisions)."""
    decisions = sum(r.get("decisions", 0) or 0 for r in rows)
    if not decisions:
        return None, ""
    if all(r.get("timing", {}).get("seconds_per_decision") is not None for r in rows):
        total = sum(r["timing"]["seconds_per_decision"] * (r.get("decisions", 0) or 0) for r in rows)
        return total / decisions, "the agent's decide"
    wall = sum(r.get("timing", {}).get("wall_time", 0.0) or 0.0 for r in rows)
    return wall / decisions, "episode wall time / decisions"


def table(rows: list[dict], agent: str = "") -> str:
    """fetch_expert's table over the scored episodes (the agent answered), the number of
    unavailable ones, the seconds per decision and the paper's reference line."""
    from benchmarks.fetch_expert import table as expert_table

    unavailable = sum(1 for r in rows if r.get("agent_unavailable"))
    rows = [r for r in rows if not r.get("agent_unavailable")]
    md = expert_table(rows)
    gone = f"agent_unavailable (episodes not scored: the server did not answer) | {unavailable}"
    if not rows:
        return md + (f"; {gone.replace(' |', ':')}" if unavailable else "")
    spd, what = seconds_per_decision(rows)
    r = REFERENCE
    extra = [
        f"| agent | `{agent}` |" if agent else None,
        f"| {gone} |" if unavailable else None,
        f"| seconds per decision ({what}) | {spd:.2f} s |" if spd is not None else "| seconds per decision | n/a |",
        (f"| reference: {r['name']} | strict {100 * r['success_strict']:.1f} %, lenient "
         f"{100 * r['success_lenient']:.1f} %, {r['dead_loops']} dead loops |"),
    ]
    return md + "\n" + "\n".join(x for x in extra if x)


def main(argv=None) -> int:
    from benchmarks.fetch_expert import add_episode_options, episode_seeds, run_episodes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default="embedded", help="the deciding agent spec (default %(default)s)")
    ap.add_argument("--max-steps", type=int, default=None, help="decision limit per episode (default: the scenario's)")
    add_episode_options(ap, out=str(ROOT / "out" / "bench_owmm_episodes"))
    args = ap.parse_args(argv)

    from common.errors import UserError
    from diagrams.fetch.spec import FetchRunSpec
    from diagrams.runs import check_specs
    from scenarios.fetch.schema import parse_agent_spec

    try:
        parse_agent_spec(args.agent, file="--agent", field="agent")  # names the option, not the scenario
        typed = [FetchRunSpec(scenario=args.scenario, seed=seed, agent=args.agent, max_steps=args.max_steps)
                 for seed in episode_seeds(args)]
        check_specs(typed[:1])  # a malformed --max-steps or scenario fails here, not in every worker
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    specs = [s.as_dict() for s in typed]
    return run_episodes(args, specs, script="benchmarks/owmm_episodes.py", argv=argv,
                        table_of=lambda rows: table(rows, args.agent))


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
