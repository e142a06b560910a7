"""Runs of either robot as data, for many-run evaluation (`app.py eval`, `calibrate`, the
benchmarks): a typed spec per robot (diagrams/g1/spec.py, diagrams/fetch/spec.py), its
report form, the worker that runs one, and seed ranges.

`run_row(spec_dict)` is the worker of common/evaluation.py's engines (picklable by name):
it reads the spec back (`spec_from_dict`), runs it through the robot's one run function
(`diagrams.g1.run.run`, `diagrams.fetch.run.run`) and returns the summary as a report row
(`row_of`: without the record directory's file list and the Fetch history text).

Seeds (`parse_seeds`): `A:B` is A, A+1, ..., B-1; `A,B,C` those; `N` one; `SPLIT:N` (Fetch:
train, val, test, test_unseen) the first N episode seeds of that split.
"""
from __future__ import annotations

from common.errors import UserError
from common.options import SEED_MAX, check_seed
from diagrams.fetch.spec import FetchRunSpec
from diagrams.g1.spec import G1RunSpec

RunSpec = G1RunSpec | FetchRunSpec
SPECS = {"g1": G1RunSpec, "fetch": FetchRunSpec}
MAX_RUNS = 100_000


def spec_from_dict(d: dict) -> RunSpec:
    """The typed spec of a report's spec dict (`"robot"` says which)."""
    robot = d.get("robot")
    if robot not in SPECS:
        raise UserError(f"run spec: robot must be one of {', '.join(SPECS)}, got {robot!r}")
    return SPECS[robot].from_dict(d)


def run_summary(spec: RunSpec) -> dict:
    """The summary of one run, through the robot's one run function (no record directory)."""
    if isinstance(spec, G1RunSpec):
        from diagrams.g1.run import run

        return dict(run(spec).summary)
    from diagrams.fetch.run import run

    return dict(run(spec))


def row_of(summary: dict) -> dict:
    """A report row: the summary without the record directory's file list and the Fetch
    history text (an empty `error` is left out)."""
    row = {k: v for k, v in summary.items() if k not in ("files", "history")}
    if row.get("error") == "":
        row.pop("error")
    return row


def run_row(spec: dict) -> dict:
    """The row of one run (the evaluation engines' worker)."""
    return row_of(run_summary(spec_from_dict(spec)))


def describe(spec: dict, row: dict) -> str:
    """One line per finished run."""
    head = f"{spec['scenario']} seed {spec['seed']}"
    if row.get("runner_error"):
        return head
    if spec["robot"] == "fetch":
        return (f"{head}: strict {row.get('success_strict')} lenient {row.get('success_lenient')} "
                f"decisions {row.get('decisions')}" + (" [agent unavailable]" if row.get("agent_unavailable") else ""))
    failed = [c.get("reason", "") for c in row.get("outcomes", []) if not c.get("passed")]
    return f"{head}: success {row.get('success')}" + (f" ({'; '.join(failed)})" if failed else "") + \
        (f" [{row.get('status')}: {row.get('error')}]" if row.get("status") not in (None, "ok") else "")


def parse_seeds(text: str) -> list[int]:
    """`A:B`, `A,B,C`, `N` or `SPLIT:N` (see the module docstring); one-line errors."""
    from scenarios.fetch.homes import SPLIT_BASE, split_seeds

    text = text.strip()
    head, sep, tail = text.partition(":")
    try:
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


def check_specs(specs: list[RunSpec]) -> None:
    """Fails before any run when a spec is malformed (the checks the run itself makes). Specs
    that differ only in their seed load their scenario once."""
    from dataclasses import replace

    checked = set()
    for spec in specs:
        key = replace(spec, seed=None)
        if key in checked:
            check_seed(spec.seed)
            continue
        spec.check()
        checked.add(key)
