"""`app.py eval`: many seeded runs of one or more scenarios, on a process pool or Ray.

    python app.py eval g1/grasp_lift g1/wipe_table --seeds 0:5 --pin-label --workers 2 --out out/eval.json
    python app.py eval fetch/pick_place --seeds val:100 --workers 2 --out out/fetch_val.json
    python app.py eval g1/apply_pressure --seeds 0:5 --gains right:10,3 --perturb height=-0.02 \
        --ray local --out out/stiff_low.json

Each run is a typed spec (diagrams/g1/spec.py, diagrams/fetch/spec.py: the scenario, the seed
and the same options as `app.py run`, cli/options.py), run by the robot's one run function in
a worker that builds its own diagram (diagrams/runs.py: run_row; common/evaluation.py holds
the engines and the report format). A row is the run's summary.json without the record
directory's file list and the Fetch history text.

Seeds: `A:B` is A, A+1, ..., B-1; `A,B,C` those; `N` one; `SPLIT:N` (fetch: train, val,
test, test_unseen) the first N episode seeds of that split.

A Ray cluster on several machines (same repository checkout and .venv, same path; the
token of `ray get-auth-token --generate` in ~/.ray/auth_token and RAY_AUTH_MODE=token on
each): on the head, `ray start --head --port=6379`; on each other machine, `ray start
--address=HEAD_IP:6379`; then `app.py eval ... --ray HEAD_IP:6379` from any of them.
`--ray local` starts a one-machine instance with `--workers` CPUs and stops it at the end.

A row with `runner_error` is a run the runner could not get (its worker raised, or died on
every attempt); the exit code is then 1 and `--resume` runs those rows again
(docs/evaluation.md).
"""
from __future__ import annotations

import sys
from pathlib import Path

from cli.options import add_robot_options, spec_from_args
from common.errors import UserError
from common.evaluation import evaluate, success_summary, summary_lines, write_report
from common.options import check_int
from diagrams.runs import check_specs, describe, parse_seeds, run_row
from scenarios.catalog import resolve


def make_specs(args) -> list:
    """The typed spec of every (scenario, seed), in order."""
    seeds = parse_seeds(args.seeds)
    specs = []
    for name in args.scenarios:
        ref = resolve(name)  # one line naming the known scenarios
        specs += [spec_from_args(args, name, ref.robot, s) for s in seeds]
    return specs


def cmd_eval(args) -> int:
    check_int(args.workers, "--workers", lo=1, hi=256)
    out = Path(args.out)
    if out.suffix != ".json":
        raise UserError(f"--out {out}: the report is a .json file")
    if out.is_dir():
        raise UserError(f"--out {out}: is a directory")
    if out.exists() and not args.resume:
        raise UserError(f"--out {out}: exists; pass --resume to skip the runs already in it, or remove it")
    specs = make_specs(args)
    check_specs(specs)
    engine = "ray" if args.ray else "process"
    report = evaluate([s.as_dict() for s in specs], run_row, workers=args.workers, engine=engine,
                      ray_address=args.ray or "local", out=out, resume=args.resume,
                      command=["app.py", *sys.argv[1:]] if sys.argv else [], describe=describe)
    runs = report["runs"]
    report["summary"] = success_summary(runs)
    write_report(out, report)
    # Runner errors and Fetch episodes whose agent's server did not answer: not scored.
    errors, unavailable = report["summary"]["all"]["runner_errors"], report["summary"]["all"]["agent_unavailable"]
    minutes = report["wall_time"] / 60
    first, *per_scenario = summary_lines(report["summary"])
    print(first + (f", {errors} runner errors (--resume runs them again)" if errors else "")
          + (f", agent_unavailable: {unavailable} (not scored; --resume runs them again)" if unavailable else "")
          + f"; {len(runs)} runs in {report['wall_time']:.0f} s on {engine} x {args.workers}"
          + (f" ({len(runs) / minutes:.1f} runs/min)" if minutes > 0 else "") + f"; wrote {out}")
    for line in per_scenario:
        print(line)
    return 0 if errors == 0 else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("eval", help="run many seeded scenarios on a process pool or Ray; one JSON report")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="g1/NAME, fetch/NAME or a scenario file")
    p.add_argument("--seeds", required=True, help="A:B (B excluded), A,B,C, N, or SPLIT:N for Fetch splits")
    p.add_argument("--out", required=True, metavar="REPORT.json", help="the report (rewritten after every run)")
    p.add_argument("--workers", type=int, default=1, help="parallel workers (default %(default)s: this process)")
    p.add_argument("--ray", metavar="ADDRESS|local",
                   help="run on Ray: `local` starts one here, an address joins a cluster")
    p.add_argument("--resume", action="store_true",
                   help="skip the results already in --out (rows with a runner_error run again)")
    add_robot_options(p)
    p.set_defaults(func=cmd_eval)
