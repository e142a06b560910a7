"""`app.py list | run | render` for the G1 tabletop scenarios (fetch/... scenarios are
dispatched to diagrams.fetch_cli when it is present)."""
from __future__ import annotations

import logging
from pathlib import Path

from PIL import Image

from common.errors import UserError
from common.jsonio import write_json
from common.options import check_seed
from scenarios.catalog import ScenarioRef, resolve
from scenarios.g1.schema import (
    load_scenario_file,
    sample_instance,
    with_overrides,
    with_perturbation,
)

log = logging.getLogger(__name__)


def parse_pins(gains: list[str] | None, angles: list[str] | None, base):
    """ControlParameters from `base` with --gains [ARM:]K,D (paper scale, isotropic, or
    [ARM:]Kx/Ky/Kz,Dx/Dy/Dz) and --gripper-angle [ARM:]RAD applied; both arms when ARM is
    omitted. Values are checked against the safety envelope (one-line errors)."""
    from dataclasses import replace

    from common.envelope import D_MAX, K_MAX, check_gain_vector, check_gripper_angle
    arms = {"left": base.left, "right": base.right}

    def split(text, flag):
        side, _, value = text.rpartition(":")
        if side and side not in arms:
            raise UserError(f"{flag} {text!r}: arm must be left or right")
        return ([side] if side else list(arms)), value

    for text in gains or []:
        sides, value = split(text, "--gains")
        parts = value.split(",")
        if len(parts) != 2:
            raise UserError(f"--gains {text!r}: expected [ARM:]K,D (e.g. right:2,1 or 2/2/4,1/1/2)")
        vecs = []
        for part, name, upper in ((parts[0], "K", K_MAX), (parts[1], "D", D_MAX)):
            try:
                nums = [float(x) for x in part.split("/")]
            except ValueError:
                raise UserError(f"--gains {text!r}: {name} must be numbers") from None
            vecs.append(check_gain_vector(nums * 3 if len(nums) == 1 else nums, name=name, upper=upper,
                                          where=f"--gains {text}"))
        for side in sides:
            arms[side] = replace(arms[side], K=vecs[0], D=vecs[1])
    for text in angles or []:
        sides, value = split(text, "--gripper-angle")
        angle = check_gripper_angle(value, where=f"--gripper-angle {text}")
        for side in sides:
            arms[side] = replace(arms[side], gripper_angle=angle)
    note = "pinned by --gains/--gripper-angle" if (gains or angles) else base.note
    return replace(base, left=arms["left"], right=arms["right"], note=note)


def run_g1(args, ref: ScenarioRef) -> int:
    """`app.py run g1/NAME|FILE.yaml`: one G1 run (perception -> retrieval -> impedance by
    default). `ref` is the resolved scenario (diagrams/cli.py has checked the options)."""
    from diagrams.g1.pipeline import ParameterSource, default_control_parameters
    from diagrams.g1.run import run_instance
    from models.g1.config import load_station_config
    record = Path(args.record) if args.record else None
    base = default_control_parameters(load_station_config())
    if args.label is not None and not args.label.strip():
        raise UserError("--label must not be empty")
    if args.label is not None and args.vlm is not None:
        raise UserError("--label and --vlm exclude each other (a pinned label skips perception)")
    pins = None
    if args.gains or args.gripper_angle:
        pins = lambda p: parse_pins(args.gains, args.gripper_angle, p)  # noqa: E731
        pins(base)  # validate before the run
    source = ParameterSource(label=args.label, vlm=None if args.label is not None else (args.vlm or "embedded"),
                             pins=pins, trust_remote_code=args.trust_remote_code)
    scenario = with_perturbation(load_scenario_file(ref.path), getattr(args, "perturb", None))
    if args.duration is not None:
        scenario = with_overrides(scenario, duration=args.duration)
    result = run_instance(sample_instance(scenario, args.seed), record_dir=record, source=source, name=ref.name)
    s = result.summary
    rtf = s["real_time_factor"]
    tracking = " ".join(f"{side} mean {v['mean_error'] * 100:.1f} cm / max {v['max_error'] * 100:.1f} cm"
                        for side, v in s["tracking"].items())
    if "success" in s:
        failed = [f"{c['kind']} {c.get('object') or c.get('arm')}: {c['reason']}" for c in s["outcomes"] if not c["passed"]]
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
    print(f"{args.name} seed {s['seed']}: {s['status']}, {s['sim_time']:.2f} s simulated in "
          f"{s['wall_time']:.2f} s (real-time factor {rtf:.2f}); tracking {tracking}" if rtf else
          f"{args.name}: {s['status']}")
    if record:
        print(f"wrote {record}/recording.html, head_camera.png, timeseries.csv, summary.json")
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


def ground_truth(instance, station) -> dict:
    """The instance's task and object poses (`station`: the G1Station it was built into)."""
    gt = instance.scenario.ground_truth
    fixed = {o.name for o in instance.scenario.objects if o.fixed}
    objects = []
    for name, X in station.X_WO.items():
        objects.append({"name": name, "xyz": [round(float(v), 5) for v in X.translation()],
                        "quaternion_wxyz": [round(float(v), 6) for v in X.rotation().ToQuaternion().wxyz()],
                        "fixed": name in fixed})
    return {"task_label": gt.task_label, "impedance_id": gt.impedance_id, "gripper_id": gt.gripper_id,
            "seed": instance.seed, "objects": objects}


def render_instance(name: str, seed: int | None, out: Path) -> dict:
    """Renders the head camera for the randomized instance of scenario `name` (g1/NAME or a
    YAML file's path); writes out (PNG) and its ground truth beside it (same name, .json).
    Returns the ground truth."""
    from diagrams.g1.pipeline import build_g1_pipeline
    from diagrams.g1.run import head_camera_image
    instance = sample_instance(load_scenario_file(resolve(name).path), seed)
    pipeline = build_g1_pipeline(instance)
    context = pipeline.diagram.CreateDefaultContext()  # the plant's defaults: the instance's state
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(head_camera_image(pipeline, context)).save(out)
    truth = {"scenario": name, **ground_truth(instance, pipeline.station)}
    write_json(out.with_suffix(".json"), truth)
    return truth


def cmd_render(args) -> int:
    if resolve(args.name).robot != "g1":
        raise UserError(f"render: only G1 scenarios render a head-camera task image, got {args.name}")
    check_seed(args.seed)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {out}")
    render_instance(args.name, args.seed, out)
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("render", help="render the head camera of a randomized instance + ground truth")
    p.add_argument("name")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.set_defaults(func=cmd_render)
