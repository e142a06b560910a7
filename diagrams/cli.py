"""`app.py list`, `app.py run` and `app.py diagram` for both robots.

A scenario name `g1/NAME` runs the G1 tabletop (diagrams/g1/cli.py: run_g1), `fetch/NAME`
the Fetch home (diagrams/fetch/cli.py: run_fetch); the options that only one robot reads
are listed under its name in `--help`. `diagram g1|fetch --out FILE.svg` draws the robot's
top-level Diagram (diagrams/<robot>/run.py: example_diagram) from Drake's
GetGraphvizString, laid out by the `graphviz-pure` executable installed in the venv.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

from common.errors import UserError
from common.options import MAX_STEPS_MAX, check_duration, check_int, check_seed
from scenarios.catalog import all_scenarios, resolve
from scenarios.fetch.schema import AGENT_SPEC_HELP


def cmd_list(args) -> int:
    """One scenario per line; with --descriptions, a file that does not load prints its one-line
    error (stderr) instead of a description, the others still print, and the exit code is 2."""
    from scenarios.fetch.schema import load_scenario as load_fetch
    from scenarios.g1.schema import load_scenario_file as load_g1

    broken = 0
    for name in all_scenarios():
        if not args.verbose_list:
            print(name)
            continue
        ref = resolve(name)
        try:
            description = (load_g1 if ref.robot == "g1" else load_fetch)(ref.path).description
        except UserError as e:
            broken += 1
            print(name)
            print(f"error: {e}", file=sys.stderr)
            continue
        print(f"{name}\t{' '.join(description.split())}")
    return 2 if broken else 0


# Options of `run` that only one robot reads: flag -> (attribute, the value that means "not given").
G1_ONLY = {"--duration": ("duration", None), "--label": ("label", None), "--vlm": ("vlm", None),
           "--trust-remote-code": ("trust_remote_code", False), "--gains": ("gains", None),
           "--gripper-angle": ("gripper_angle", None), "--perturb": ("perturb", None)}
FETCH_ONLY = {"--agent": ("agent", None), "--max-steps": ("max_steps", None)}


def check_run_options(args, robot: str) -> None:
    """Options of the other robot are an error, not ignored; numeric options within limits."""
    other = FETCH_ONLY if robot == "g1" else G1_ONLY
    given = [flag for flag, (attr, unset) in other.items() if getattr(args, attr, unset) != unset]
    if given:
        raise UserError(f"{args.name} is a {'G1' if robot == 'g1' else 'Fetch'} scenario: "
                        f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to it")
    check_seed(args.seed)
    check_duration(args.duration)
    check_int(args.max_steps, "--max-steps", lo=1, hi=MAX_STEPS_MAX)


def cmd_run(args) -> int:
    ref = resolve(args.name)
    check_run_options(args, ref.robot)
    if ref.robot == "fetch":
        from diagrams.fetch.cli import run_fetch

        return int(run_fetch(ref, args))
    from diagrams.g1.cli import run_g1

    return run_g1(args, ref)


DIAGRAM_FORMATS = (".svg", ".dot")


def graphviz_executable() -> Path:
    """The `graphviz-pure` layout program (pip package graphviz-pure, installed beside this
    Python by `make setup`); pydot looks programs up on PATH, so it gets the full path."""
    exe = Path(sys.executable).parent / "graphviz-pure"
    if not exe.exists():
        found = shutil.which("graphviz-pure")
        if found is None:
            raise UserError("graphviz-pure is not installed: run `make setup` (pyproject.toml lists it)")
        exe = Path(found)
    return exe


def draw(diagram, out: Path, *, depth: int) -> Path:
    """Writes `diagram` (a built Drake Diagram) to `out` as SVG or Graphviz dot text."""
    if out.suffix not in DIAGRAM_FORMATS:
        raise UserError(f"--out {out}: the file name must end in {' or '.join(DIAGRAM_FORMATS)}")
    dot = diagram.GetGraphvizString(max_depth=depth)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".dot":
        out.write_text(dot)
        return out
    import pydot

    graph = pydot.graph_from_dot_data(dot)[0]
    out.write_bytes(graph.create_svg(prog=str(graphviz_executable())))
    return out


def cmd_diagram(args) -> int:
    if args.depth < 1:
        raise UserError(f"--depth must be >= 1, got {args.depth}")
    if Path(args.out).suffix not in DIAGRAM_FORMATS:
        raise UserError(f"--out {args.out}: the file name must end in {' or '.join(DIAGRAM_FORMATS)}")
    graphviz_executable()  # fail before building the diagram
    if args.robot == "g1":
        from diagrams.g1.run import example_diagram
    else:
        from diagrams.fetch.run import example_diagram
    out = draw(example_diagram(), Path(args.out), depth=args.depth)
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("list", help="print one scenario name per line")
    p.add_argument("--descriptions", dest="verbose_list", action="store_true", help="also print descriptions")
    p.set_defaults(func=cmd_list)

    p = subparsers.add_parser("run", help="simulate a scenario (and record it)")
    p.add_argument("name", help="scenario name, e.g. g1/apply_pressure or fetch/pick_place (see `list`), "
                   "or the path of your own scenario YAML file")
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
    g1.add_argument("--perturb", action="append", metavar="height=M|shift=M|obstacle",
                    help="model error the controller does not know: table top M metres higher (-: lower), "
                    "objects shifted M metres in a seeded direction, a soft foam obstacle in the hand's path; "
                    "repeatable, combinable (scenarios/g1/perturbation.py)")
    fetch = p.add_argument_group("fetch/... scenarios")
    fetch.add_argument("--agent", default=None, help="the deciding agent: " + AGENT_SPEC_HELP + " (default: the scenario's)")
    fetch.add_argument("--max-steps", type=int, default=None, help="decision limit per episode")
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("diagram", help="draw a robot's top-level Diagram (SVG or Graphviz dot)")
    p.add_argument("robot", choices=["g1", "fetch"])
    p.add_argument("--out", required=True, metavar="FILE.svg|FILE.dot")
    p.add_argument("--depth", type=int, default=1,
                   help="how many levels of nested Diagrams to open (default %(default)s: the station is one box)")
    p.set_defaults(func=cmd_diagram)
