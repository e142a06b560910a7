"""`app.py list` and `app.py run` for both robots: a scenario name `g1/NAME` runs the G1
tabletop (diagrams/g1/cli.py: run_g1), `fetch/NAME` the Fetch home (diagrams/fetch/cli.py:
run_fetch). The options that only one robot reads are listed under its name in `--help`."""
from __future__ import annotations

from scenarios.catalog import all_scenarios, check_known


def cmd_list(args) -> int:
    from scenarios.fetch.schema import load_scenario as load_fetch
    from scenarios.fetch.schema import scenario_path
    from scenarios.g1.schema import load_scenario as load_g1

    for name in all_scenarios():
        if args.verbose_list:
            description = (load_g1(name) if name.startswith("g1/") else load_fetch(scenario_path(name))).description
            print(f"{name}\t{description.strip()}")
        else:
            print(name)
    return 0


def cmd_run(args) -> int:
    check_known(args.name)
    if args.name.startswith("fetch/"):
        from diagrams.fetch.cli import run_fetch

        return int(run_fetch(args.name, args))
    from diagrams.g1.cli import run_g1

    return run_g1(args)


def register(subparsers) -> None:
    p = subparsers.add_parser("list", help="print one scenario name per line")
    p.add_argument("--descriptions", dest="verbose_list", action="store_true", help="also print descriptions")
    p.set_defaults(func=cmd_list)

    p = subparsers.add_parser("run", help="simulate a scenario (and record it)")
    p.add_argument("name", help="scenario name, e.g. g1/apply_pressure or fetch/pick_place (see `list`)")
    p.add_argument("--record", metavar="DIR", help="write recording.html, summary.json and the run's logs to DIR")
    p.add_argument("--seed", type=int, metavar="N", help="randomization / episode seed (default: the scenario's)")
    g1 = p.add_argument_group("g1/... scenarios")
    g1.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the scenario's)")
    g1.add_argument("--label", metavar="TEXT", help="pin the task label (skips perception; retrieval still runs)")
    g1.add_argument("--vlm", metavar="embedded|hf:DIR", default=None,
                    help="perception backend reading the head camera (default: embedded)")
    g1.add_argument("--trust-remote-code", action="store_true", help="allow a local model's own code (Molmo)")
    g1.add_argument("--gains", action="append", metavar="[ARM:]K,D",
                    help="override the retrieved impedance gains, paper scale (e.g. right:2,1 or 4,1.5 for both arms); repeatable")
    g1.add_argument("--gripper-angle", action="append", metavar="[ARM:]RAD",
                    help="pin the gripper closing angle in radians (e.g. right:0.22); repeatable")
    fetch = p.add_argument_group("fetch/... scenarios")
    fetch.add_argument("--agent", default="expert", help="the deciding agent (default %(default)s)")
    fetch.add_argument("--max-steps", type=int, default=None, help="decision limit per episode")
    p.set_defaults(func=cmd_run)
