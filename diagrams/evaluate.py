"""`app.py eval`: many seeded runs of one or more scenarios, on a process pool or Ray.

    python app.py eval g1/grasp_lift g1/wipe_table --seeds 0:5 --pin-label --workers 2 --out out/eval.json
    python app.py eval fetch/pick_place --seeds test:100 --workers 2 --out out/fetch_test.json
    python app.py eval g1/apply_pressure --seeds 0:5 --gains right:10,3 --perturb height=-0.02 \
        --ray local --out out/stiff_low.json

Each run is a spec (`spec_g1` / `spec_fetch`: the scenario, the seed and the options
below), run by `run_spec` in a worker that builds its own diagram (common/evaluation.py
holds the engines and the report format). A G1 row is the run's summary.json (success,
outcome checks, forces, tracking, what perception and retrieval chose, the perturbation);
a Fetch row is the episode's summary.json without the history text (success_strict,
success_lenient, stages, dead_loop, decisions).

Seeds: `A:B` is A, A+1, ..., B-1; `A,B,C` those; `N` one; `SPLIT:N` (fetch: train, val,
test, test_unseen) the first N episode seeds of that split.

A Ray cluster on several machines: on the head, `ray start --head --port=6379`; on each
other machine (same repository checkout and .venv, same path), `ray start
--address=HEAD_IP:6379`; then `app.py eval ... --ray HEAD_IP:6379` from any of them.
`--ray local` starts a one-machine instance with `--workers` CPUs and stops it at the end.
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path

from common.errors import UserError
from common.evaluation import evaluate
from common.options import MAX_STEPS_MAX, SEED_MAX, check_duration, check_int
from scenarios.fetch.schema import AGENT_SPEC_HELP

log = logging.getLogger(__name__)

MAX_RUNS = 100_000


def parse_seeds(text: str) -> list[int]:
    """`A:B`, `A,B,C`, `N` or `SPLIT:N` (see the module docstring); one-line errors."""
    text = text.strip()
    head, sep, tail = text.partition(":")
    try:
        from scenarios.fetch.homes import SPLIT_BASE, split_seeds

        if sep and head in SPLIT_BASE:
            seeds = split_seeds(head, int(tail))
        elif sep:
            a, b = int(head), int(tail)
            if b <= a:
                raise UserError(f"--seeds {text!r}: A:B needs B > A (B is not included)")
            seeds = list(range(a, b))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError as e:
        raise UserError(f"--seeds {text!r}: expected A:B, A,B,C, N or SPLIT:N ({e})") from None
    if not seeds or len(seeds) > MAX_RUNS:
        raise UserError(f"--seeds {text!r}: between 1 and {MAX_RUNS} seeds")
    if len(set(seeds)) != len(seeds):
        raise UserError(f"--seeds {text!r}: a seed is named twice")
    for s in seeds:
        if not 0 <= s <= SEED_MAX:
            raise UserError(f"--seeds {text!r}: seed {s} outside [0, {SEED_MAX}]")
    return seeds


# -- specs --------------------------------------------------------------------------------------
def spec_g1(scenario: str, seed: int, *, label: str | None = None, pin_label: bool = False,
            gains: list[str] | None = None, gripper_angle: list[str] | None = None,
            perturb: list[str] | None = None, duration: float | None = None, vlm: str | None = None) -> dict:
    """One G1 run: perception by `vlm` (default embedded) unless `label` is pinned or
    `pin_label` pins the scenario's ground-truth label (to evaluate control alone)."""
    spec = {"robot": "g1", "scenario": scenario, "seed": int(seed)}
    for key, value in (("label", label), ("gains", gains), ("gripper_angle", gripper_angle),
                       ("perturb", perturb), ("duration", duration), ("vlm", vlm)):
        if value:
            spec[key] = list(value) if isinstance(value, (list, tuple)) else value
    if pin_label:
        spec["pin_label"] = True
    return spec


def spec_fetch(scenario: str, seed: int, *, agent: str | None = None, max_steps: int | None = None) -> dict:
    spec = {"robot": "fetch", "scenario": scenario, "seed": int(seed)}
    if agent:
        spec["agent"] = agent
    if max_steps:
        spec["max_steps"] = int(max_steps)
    return spec


# -- workers ------------------------------------------------------------------------------------
def run_spec(spec: dict) -> dict:
    """The row of one run (a worker's function; picklable by name)."""
    return (_run_g1 if spec["robot"] == "g1" else _run_fetch)(spec)


def _g1_scenario(spec: dict):
    """The scenario of a G1 spec with its duration and perturbations applied."""
    from scenarios.catalog import resolve
    from scenarios.g1.schema import load_scenario_file, with_overrides

    scenario = load_scenario_file(resolve(spec["scenario"]).path)
    if spec.get("duration") is not None:
        scenario = with_overrides(scenario, duration=spec["duration"])
    if spec.get("perturb"):
        from scenarios.g1.schema import with_perturbation
        scenario = with_perturbation(scenario, list(spec["perturb"]))
    return scenario


def _run_g1(spec: dict) -> dict:
    from diagrams.g1.cli import parse_pins
    from diagrams.g1.pipeline import ParameterSource
    from diagrams.g1.run import run_instance
    from scenarios.catalog import resolve
    from scenarios.g1.schema import sample_instance

    scenario = _g1_scenario(spec)
    label = scenario.ground_truth.task_label if spec.get("pin_label") else spec.get("label")
    pins = None
    if spec.get("gains") or spec.get("gripper_angle"):
        pins = lambda p: parse_pins(spec.get("gains"), spec.get("gripper_angle"), p)  # noqa: E731
    source = ParameterSource(label=label, vlm=None if label else (spec.get("vlm") or "embedded"), pins=pins)
    name = resolve(spec["scenario"]).name
    summary = dict(run_instance(sample_instance(scenario, spec["seed"]), source=source, name=name).summary)
    summary.pop("files", None)
    return summary


def _run_fetch(spec: dict) -> dict:
    from diagrams.fetch.run import run_episode
    from scenarios.catalog import resolve
    from scenarios.fetch.homes import scenario_episode
    from scenarios.fetch.schema import load_scenario

    overrides = {"seed": spec["seed"]}
    for key in ("agent", "max_steps"):
        if spec.get(key) is not None:
            overrides[key] = spec[key]
    scenario = load_scenario(resolve(spec["scenario"]).path, overrides=overrides)
    summary = dict(run_episode(episode=scenario_episode(scenario, scenario.seed), scenario=scenario))
    summary.pop("history", None)
    if summary.get("error") == "":
        summary.pop("error")
    summary["success"] = bool(summary.get("success_strict"))
    return summary


def describe(spec: dict, row: dict) -> str:
    """One line per finished run."""
    head = f"{spec['scenario']} seed {spec['seed']}"
    if row.get("runner_error"):
        return head
    if spec["robot"] == "fetch":
        return (f"{head}: strict {row.get('success_strict')} lenient {row.get('success_lenient')} "
                f"decisions {row.get('decisions')}")
    failed = [c.get("reason", "") for c in row.get("outcomes", []) if not c.get("passed")]
    return f"{head}: success {row.get('success')}" + (f" ({'; '.join(failed)})" if failed else "") + \
        (f" [{row.get('status')}: {row.get('error')}]" if row.get("status") not in (None, "ok") else "")


# -- the command --------------------------------------------------------------------------------
def make_specs(args) -> list[dict]:
    from scenarios.catalog import resolve

    seeds = parse_seeds(args.seeds)
    specs = []
    for name in args.scenarios:
        ref = resolve(name)  # one line naming the known scenarios
        if ref.robot == "g1":
            if args.agent or args.max_steps:
                raise UserError(f"{name} is a G1 scenario: --agent and --max-steps do not apply to it")
            if args.label is not None and args.pin_label:
                raise UserError("--label and --pin-label exclude each other")
            if args.label is not None and not args.label.strip():
                raise UserError("--label must not be empty")
            specs += [spec_g1(name, s, label=args.label, pin_label=args.pin_label, gains=args.gains,
                              gripper_angle=args.gripper_angle, perturb=args.perturb, duration=args.duration,
                              vlm=args.vlm) for s in seeds]
        else:
            g1_only = [f for f, v in (("--label", args.label), ("--pin-label", args.pin_label), ("--gains", args.gains),
                                      ("--gripper-angle", args.gripper_angle), ("--perturb", args.perturb),
                                      ("--duration", args.duration), ("--vlm", args.vlm)) if v]
            if g1_only:
                raise UserError(f"{name} is a Fetch scenario: {', '.join(g1_only)} do not apply to it")
            specs += [spec_fetch(name, s, agent=args.agent, max_steps=args.max_steps) for s in seeds]
    return specs


def check_specs(specs: list[dict]) -> None:
    """Fails before any run when an option is malformed (the same checks a run makes)."""
    from diagrams.g1.pipeline import default_control_parameters
    from models.g1.config import load_station_config

    base = None
    for spec in specs:
        if spec["robot"] == "g1":
            if spec.get("gains") or spec.get("gripper_angle"):
                from diagrams.g1.cli import parse_pins
                base = base or default_control_parameters(load_station_config())
                parse_pins(spec.get("gains"), spec.get("gripper_angle"), base)
            if spec.get("perturb"):
                _g1_scenario(spec)
        else:
            from scenarios.catalog import resolve
            from scenarios.fetch.schema import load_scenario
            load_scenario(resolve(spec["scenario"]).path,
                          overrides={k: spec[k] for k in ("seed", "agent", "max_steps") if k in spec})


def cmd_eval(args) -> int:
    check_int(args.workers, "--workers", lo=1, hi=256)
    check_duration(args.duration)
    check_int(args.max_steps, "--max-steps", lo=1, hi=MAX_STEPS_MAX)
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
    report = evaluate(specs, run_spec, workers=args.workers, engine=engine, ray_address=args.ray or "local",
                      out=out, resume=args.resume, command=["app.py", *sys.argv[1:]] if sys.argv else [],
                      describe=describe)
    runs = report["runs"]
    ok = sum(1 for r in runs if r.get("success"))
    errors = sum(1 for r in runs if r.get("runner_error"))
    minutes = report["wall_time"] / 60
    print(f"{ok}/{len(runs)} runs succeeded" + (f", {errors} raised (runner_error)" if errors else "")
          + f"; {len(runs)} runs in {report['wall_time']:.0f} s on {engine} x {args.workers}"
          + (f" ({len(runs) / minutes:.1f} runs/min)" if minutes > 0 else "") + f"; wrote {out}")
    return 0 if errors == 0 else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("eval", help="run many seeded scenarios on a process pool or Ray; one JSON report")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="g1/NAME, fetch/NAME or a scenario file")
    p.add_argument("--seeds", required=True, help="A:B (B excluded), A,B,C, N, or SPLIT:N for Fetch splits")
    p.add_argument("--out", required=True, metavar="REPORT.json", help="the report (rewritten after every run)")
    p.add_argument("--workers", type=int, default=1, help="parallel workers (default %(default)s: this process)")
    p.add_argument("--ray", metavar="ADDRESS|local", help="run on Ray: `local` starts one here, an address joins a cluster")
    p.add_argument("--resume", action="store_true", help="skip the runs already in --out")
    g1 = p.add_argument_group("g1/... scenarios")
    g1.add_argument("--label", help="pin this task label for every run (skips perception)")
    g1.add_argument("--pin-label", action="store_true", help="pin each scenario's ground-truth label (evaluate control alone)")
    g1.add_argument("--vlm", metavar="embedded|hf:DIR", help="perception backend (default embedded)")
    g1.add_argument("--gains", action="append", metavar="[ARM:]K,D", help="as in `run`; repeatable")
    g1.add_argument("--gripper-angle", action="append", metavar="[ARM:]RAD", help="as in `run`; repeatable")
    g1.add_argument("--perturb", action="append", metavar="KIND[=VALUE]",
                    help="model error the controller does not know: height=M, shift=M, obstacle (as in `run`)")
    g1.add_argument("--duration", type=float, help="simulated seconds per run")
    fetch = p.add_argument_group("fetch/... scenarios")
    fetch.add_argument("--agent", help="the deciding agent: " + AGENT_SPEC_HELP + " (default: the scenario's)")
    fetch.add_argument("--max-steps", type=int, help="decision limit per episode")
    p.set_defaults(func=cmd_eval)
