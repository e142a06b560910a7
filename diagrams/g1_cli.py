"""`app.py list | run | render` for the G1 tabletop scenarios (fetch/... scenarios are
dispatched to diagrams.fetch_cli when it is present)."""
from __future__ import annotations

import importlib
import json
import logging
from pathlib import Path

from PIL import Image

from common.errors import UserError
from diagrams.g1_scenario import list_scenarios as list_g1, load_scenario, sample_instance

log = logging.getLogger(__name__)


def _fetch_cli():
    try:
        return importlib.import_module("diagrams.fetch_cli")
    except ModuleNotFoundError:
        return None


def all_scenarios() -> list[str]:
    names = list_g1()
    fetch = _fetch_cli()
    if fetch is not None and hasattr(fetch, "list_scenarios"):
        names += list(fetch.list_scenarios())
    return names


def _check_known(name: str) -> None:
    known = all_scenarios()
    if name not in known:
        raise UserError(f"unknown scenario {name!r}; known: {', '.join(known)}")


def cmd_list(args) -> int:
    for name in all_scenarios():
        if args.verbose_list and name.startswith("g1/"):
            print(f"{name}\t{load_scenario(name).description}")
        else:
            print(name)
    return 0


def cmd_run(args) -> int:
    _check_known(args.name)
    if args.name.startswith("fetch/"):
        return int(_fetch_cli().run_fetch(args.name, args))
    from diagrams.g1_run import run_scenario
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0, got {args.duration}")
    record = Path(args.record) if args.record else None
    result = run_scenario(args.name, seed=args.seed, duration=args.duration, record_dir=record)
    s = result.summary
    rtf = s["real_time_factor"]
    tracking = " ".join(f"{side} mean {v['mean_error'] * 100:.1f} cm / max {v['max_error'] * 100:.1f} cm"
                        for side, v in s["tracking"].items())
    print(f"{args.name} seed {s['seed']}: {s['status']}, {s['sim_time']:.2f} s simulated in "
          f"{s['wall_time']:.2f} s (real-time factor {rtf:.2f}); tracking {tracking}" if rtf else
          f"{args.name}: {s['status']}")
    if record:
        print(f"wrote {record}/recording.html, head_camera.png, timeseries.csv, summary.json")
    return 0 if s["status"] == "ok" else 1


def ground_truth(instance, station) -> dict:
    gt = instance.scenario.ground_truth
    objects = []
    for name, X in station.X_WO.items():
        objects.append({"name": name, "xyz": [round(float(v), 5) for v in X.translation()],
                        "quaternion_wxyz": [round(float(v), 6) for v in X.rotation().ToQuaternion().wxyz()],
                        "fixed": name not in station.free_objects})
    return {"task_label": gt.task_label, "impedance_id": gt.impedance_id, "gripper_id": gt.gripper_id,
            "seed": instance.seed, "objects": objects}


def render_instance(name: str, seed: int | None, out: Path) -> dict:
    """Renders the head camera for the randomized instance; writes out (PNG) and its
    ground truth beside it (same name, .json). Returns the ground truth."""
    from diagrams.g1_run import head_camera_image
    from diagrams.g1_tabletop import build_g1_station
    instance = sample_instance(load_scenario(name), seed)
    station = build_g1_station(instance)
    context = station.diagram.CreateDefaultContext()
    station.initialize_context(context)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(head_camera_image(station, context)).save(out)
    truth = {"scenario": name, **ground_truth(instance, station)}
    out.with_suffix(".json").write_text(json.dumps(truth, indent=2) + "\n")
    return truth


def cmd_render(args) -> int:
    _check_known(args.name)
    if not args.name.startswith("g1/"):
        raise UserError(f"render: only g1/... scenarios render a head-camera task image, got {args.name}")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {out}")
    render_instance(args.name, args.seed, out)
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("list", help="print one scenario name per line")
    p.add_argument("--descriptions", dest="verbose_list", action="store_true", help="also print descriptions")
    p.set_defaults(func=cmd_list)

    p = subparsers.add_parser("run", help="simulate a scenario (and record it)")
    p.add_argument("name", help="scenario name, e.g. g1/apply_pressure (see `list`)")
    p.add_argument("--record", metavar="DIR", help="write recording.html, head_camera.png, summary.json, timeseries.csv")
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--seed", type=int, metavar="N", help="randomization seed (default: the scenario's)")
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("render", help="render the head camera of a randomized instance + ground truth")
    p.add_argument("name")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.set_defaults(func=cmd_render)
