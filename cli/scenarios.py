"""`app.py list`, `run`, `render` and `diagram` for both robots.

`run g1/NAME` and `run fetch/NAME` (or a scenario file's path) build the robot's typed run
spec from the options (cli/options.py) and hand it to the robot's one run function
(diagrams/g1/run.py: run, diagrams/fetch/run.py: run), the same one `app.py eval` uses.
`diagram g1|fetch --out FILE.svg` draws the robot's top-level Diagram from Drake's
GetGraphvizString, laid out by the `graphviz-pure` executable installed in the venv.
"""
from __future__ import annotations

import logging
import shutil
import sys
from pathlib import Path

from cli.options import add_robot_options, spec_from_args
from common.errors import UserError
from common.options import check_seed
from common.paths import REPO
from scenarios.catalog import all_scenarios, resolve

log = logging.getLogger(__name__)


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


def cmd_run(args) -> int:
    ref = resolve(args.name)
    spec = spec_from_args(args, args.name, ref.robot, args.seed)
    if ref.robot == "fetch":
        return run_fetch(spec, args.record)
    return run_g1(spec, args.record)


def run_g1(spec, record: str | None) -> int:
    """One G1 run (perception -> retrieval -> impedance by default), printed as a few lines."""
    from diagrams.g1.run import run

    record_dir = Path(record) if record else None
    s = run(spec, record_dir=record_dir).summary
    rtf = s["real_time_factor"]
    tracking = " ".join(f"{side} mean {v['mean_error'] * 100:.1f} cm / max {v['max_error'] * 100:.1f} cm"
                        for side, v in s["tracking"].items())
    if "success" in s:
        failed = [f"{c['kind']} {c.get('object') or c.get('arm')}: {c['reason']}"
                  for c in s["outcomes"] if not c["passed"]]
        print(f"success: {s['success']}" + (f" ({'; '.join(failed)})" if failed else ""))
    cp = s.get("control_parameters")
    if cp:
        task = s.get("task_inference")
        print((f"task {task['label']!r} ({task['source']}, confidence {task['confidence']:.2f}) -> " if task else "")
              + f"impedance {cp['impedance_id'] or '-'}, gripper {cp['gripper_id'] or '-'}"
              + (" [abstained: safe fallback]" if cp["abstained"] else "")
              + f"; right K {cp['right']['K'][2]:g} D {cp['right']['D'][2]:g} angle {cp['right']['gripper_angle']:g},"
              f" left K {cp['left']['K'][2]:g} D {cp['left']['D'][2]:g} angle {cp['left']['gripper_angle']:g}")
    if s.get("perturbation"):
        print(f"perturbation: {perturbation_text(s['perturbation'])}")
    print(f"{spec.scenario} seed {s['seed']}: {s['status']}, {s['sim_time']:.2f} s simulated in "
          f"{s['wall_time']:.2f} s (real-time factor {rtf:.2f}); tracking {tracking}" if rtf else
          f"{spec.scenario}: {s['status']}")
    if record_dir:
        print(f"wrote {record_dir}/recording.html, head_camera.png, timeseries.csv, summary.json")
    return 0 if s["status"] == "ok" else 1


def perturbation_text(p: dict) -> str:
    """One line for the summary's perturbation record."""
    parts = []
    if p.get("height"):
        parts.append(f"table {p['height'] * 100:+.1f} cm")
    if p.get("shift"):
        parts.append(f"shift {p['shift'] * 100:.1f} cm at {p['shift_angle_deg']:.0f} deg of {', '.join(p['shifted'])}")
    if p.get("obstacle"):
        o = p["obstacle"]
        parts.append(f"foam obstacle at ({', '.join(f'{v:.3f}' for v in o['xyz'])}) m ({o['rule']})")
    return "; ".join(parts) or "none"


def run_fetch(spec, record: str | None) -> int:
    """One Fetch episode, recorded (default directory out/fetch/NAME_SEED); exit 0 on strict
    success, 1 when the task failed."""
    from diagrams.fetch.run import run

    scenario = spec.check()
    out_dir = Path(record) if record else REPO / "out" / "fetch" / f"{resolve(spec.scenario).path.stem}_{scenario.seed}"
    summary = run(spec, out_dir=out_dir, record=True)
    log.info("%s seed %d: %s", spec.scenario, summary["seed"], summary["instruction"])
    print(f"{spec.scenario} seed {summary['seed']}: strict={summary['success_strict']} "
          f"lenient={summary['success_lenient']} steps={summary['steps']} "
          f"sim={summary['sim_time']:.1f}s rtf={summary['real_time_factor']} -> {out_dir}")
    return 0 if summary["success_strict"] else 1


def cmd_render(args) -> int:
    from diagrams.g1.run import render_instance

    if resolve(args.name).robot != "g1":
        raise UserError(f"render: only G1 scenarios render a head-camera task image, got {args.name}")
    check_seed(args.seed)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {out}")
    render_instance(args.name, args.seed, out)
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


DIAGRAM_FORMATS = (".svg", ".dot")


def graphviz_executable() -> Path:
    """The `graphviz-pure` layout program (pip package graphviz-pure, the project's `draw`
    extra, installed beside this Python); pydot looks programs up on PATH, so it gets the full path."""
    exe = Path(sys.executable).parent / "graphviz-pure"
    if not exe.exists():
        found = shutil.which("graphviz-pure")
        if found is None:
            raise UserError("diagram SVG: graphviz-pure is not installed: pip install -e '.[draw]'")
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
    try:
        import pydot
    except ImportError:
        raise UserError("diagram SVG: pydot is not installed: pip install -e '.[draw]'") from None

    graph = pydot.graph_from_dot_data(dot)[0]
    out.write_bytes(graph.create_svg(prog=str(graphviz_executable())))
    return out


def cmd_diagram(args) -> int:
    if args.depth < 1:
        raise UserError(f"--depth must be >= 1, got {args.depth}")
    if Path(args.out).suffix not in DIAGRAM_FORMATS:
        raise UserError(f"--out {args.out}: the file name must end in {' or '.join(DIAGRAM_FORMATS)}")
    if Path(args.out).suffix == ".svg":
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
    add_robot_options(p)
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("render", help="render the head camera of a randomized instance + ground truth")
    p.add_argument("name")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.set_defaults(func=cmd_render)

    p = subparsers.add_parser("diagram", help="draw a robot's top-level Diagram (SVG or Graphviz dot)")
    p.add_argument("robot", choices=["g1", "fetch"])
    p.add_argument("--out", required=True, metavar="FILE.svg|FILE.dot")
    p.add_argument("--depth", type=int, default=1,
                   help="how many levels of nested Diagrams to open (default %(default)s: the station is one box)")
    p.set_defaults(func=cmd_diagram)
