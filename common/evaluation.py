"""The evaluation runner: many seeded runs, each built and simulated in its own worker, on a
local process pool (default) or a Ray cluster, collected into one JSON report.

A run is described by a *spec*, a small JSON-able dict (at least `scenario` and `seed`; the
robot's own options besides). The worker function takes one spec and returns one row (a
dict: the run's summary fields). Drake diagrams do not pickle, so only specs and rows
cross process boundaries: each worker builds its own diagram, and keeps what is expensive
to load (networks, indexes) for the runs after its first.

Determinism: a row depends only on its spec. What measures the machine rather than the
run (wall and build times, real-time factors) is kept under the row's `timing`, so the
rest of a row is identical for the same spec on either engine (`comparable(row)`).

The report (`write_report`) is one JSON object:
  engine       "process" or "ray"
  ray_version  the installed Ray's version (engine "ray")
  ray_address  "local" or the address joined (engine "ray")
  workers      the number of parallel workers asked for
  command      the command line (list of arguments)
  runs         one object per run, in spec order: the spec's fields, then the row's;
               a run whose worker raised has `runner_error` (its exception's first line)
               and `success: false`, and the batch goes on
  wall_time    seconds from the start of the batch to the last row
It is rewritten (atomically) after every finished run, so an interrupted batch keeps every
row it finished; `resume=True` skips the specs whose key (`spec_key`) is already there.
"""
from __future__ import annotations

import logging
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

from common.errors import UserError
from common.jsonio import dumps, to_jsonable, write_json

log = logging.getLogger(__name__)

ENGINES = ("process", "ray")
# Runs per worker process before it is replaced by a fresh one: a G1 run leaves ~180 MB
# behind in its process (two pool workers reached 12 GB each after ~70 runs and the
# machine swapped); a fresh worker costs one model load (~15 s) per this many runs.
# (Ray: max_calls; the process engine: a new pool per chunk.)
TASKS_PER_WORKER = 8
# Row fields that measure the machine, not the run (moved under "timing").
TIMING_KEYS = ("wall_time", "build_time", "cpu_time", "real_time_factor", "real_time_factor_cpu",
               "seconds_per_decision", "latency_ms")


def spec_key(spec: dict) -> str:
    """A run's identity in a report: its spec as canonical JSON (sorted keys)."""
    import json
    return json.dumps(to_jsonable(spec)[0], sort_keys=True)


def split_timing(row: dict) -> dict:
    """`row` with its machine-dependent fields moved under `timing`."""
    row = dict(row)
    timing = dict(row.pop("timing", {}) or {})
    for key in TIMING_KEYS:
        if key in row:
            timing[key] = row.pop(key)
    row["timing"] = timing
    return row


def comparable(row: dict) -> dict:
    """What must be identical between two runs of the same spec: everything but timing, as
    written to the report (non-finite numbers as None, so NaN equals NaN)."""
    return to_jsonable({k: v for k, v in row.items() if k != "timing"})[0]


def thread_env(workers: int) -> dict[str, str]:
    """Thread counts for a worker, so `workers` of them share the machine's cores rather
    than each starting one thread per core (torch/OpenMP, BLAS, llvmpipe)."""
    per = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    return {"OMP_NUM_THREADS": per, "MKL_NUM_THREADS": per, "OPENBLAS_NUM_THREADS": per,
            "LP_NUM_THREADS": per}


def _init_worker(env: dict[str, str], level: int) -> None:
    os.environ.update(env)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(level)
    logging.getLogger("drake").setLevel(max(level, logging.WARNING))  # pydrake sets its own INFO


def call_safely(worker: Callable[[dict], dict], spec: dict) -> dict:
    """Runs `worker(spec)`; an exception becomes a row with `runner_error` (one line) and
    `success: false` and the traceback is logged at DEBUG, so one failed run does not end
    the batch. KeyboardInterrupt propagates."""
    t0 = time.perf_counter()
    try:
        row = dict(worker(dict(spec)))
    except Exception as e:  # noqa: BLE001 - the row says what failed
        text = str(e).strip()
        first = text.splitlines()[0] if text else ""
        log.debug("run %s failed:\n%s", spec, traceback.format_exc())
        row = {"success": False, "runner_error": f"{type(e).__name__}" + (f": {first}" if first else "")}
    row.setdefault("timing", {})
    row = split_timing(row)
    row["timing"]["runner_seconds"] = time.perf_counter() - t0
    row["timing"]["worker_pid"] = os.getpid()
    return row


# -- engines ---------------------------------------------------------------------------------
def _run_serial(worker, specs, on_row):
    for i, spec in enumerate(specs):
        on_row(i, call_safely(worker, spec))


def _run_process(worker, specs, on_row, *, workers: int, level: int):
    """Spawned workers, in chunks of `workers` x TASKS_PER_WORKER runs, each chunk on a fresh
    pool (ProcessPoolExecutor's max_tasks_per_child deadlocks on Python 3.11 when a worker
    is replaced; a new pool per chunk gives the same recycling)."""
    ctx = get_context("spawn")  # a fresh interpreter: no forked Drake/torch/VTK state
    chunk = workers * TASKS_PER_WORKER
    for start in range(0, len(specs), chunk):
        part = specs[start:start + chunk]
        with ProcessPoolExecutor(max_workers=min(workers, len(part)), mp_context=ctx, initializer=_init_worker,
                                 initargs=(thread_env(workers), level)) as pool:
            pending = {pool.submit(call_safely, worker, spec): start + i for i, spec in enumerate(part)}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = pending.pop(fut)
                        try:
                            row = fut.result()
                        except Exception as e:  # noqa: BLE001 - e.g. a worker killed by the OS
                            row = split_timing({"success": False, "runner_error": f"{type(e).__name__}: {e}"})
                        on_row(i, row)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise


def ray_version() -> str:
    try:
        import ray
    except ImportError:
        raise UserError("--ray: Ray is not installed (the project's cluster extra): pip install -e '.[cluster]'") from None
    return ray.__version__


def _run_ray(worker, specs, on_row, *, workers: int, address: str, level: int):
    import ray

    # The workers import what the driver imports: its own source folders (the repository,
    # a test's folder), not its installed packages (a cluster's machines have their own).
    paths = [p for p in sys.path if p and Path(p).is_dir() and not Path(p).resolve().is_relative_to(Path(sys.prefix).resolve())
             and not Path(p).resolve().is_relative_to(Path(sys.base_prefix).resolve())]
    env = {**thread_env(workers), "PYTHONPATH": os.pathsep.join(dict.fromkeys(paths))}
    started = False
    if not ray.is_initialized():
        runtime_env = {"env_vars": env}
        if address == "local":
            # A local instance of `workers` CPUs; the driver's modules are importable in the
            # workers because they start in this working directory (the repository).
            ray.init(num_cpus=workers, include_dashboard=False, runtime_env=runtime_env,
                     logging_level=logging.WARNING, log_to_driver=level <= logging.DEBUG)
        else:
            ray.init(address=address, runtime_env=runtime_env, logging_level=logging.WARNING,
                     log_to_driver=level <= logging.DEBUG)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0, max_calls=TASKS_PER_WORKER)(_ray_task)
        refs = {remote.remote(worker, spec, env, level): i for i, spec in enumerate(specs)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                i = refs.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - a task or worker that died
                    row = split_timing({"success": False, "runner_error": f"{type(e).__name__}: {str(e).strip()[:200]}"})
                on_row(i, row)
    finally:
        if started:
            ray.shutdown()


def _ray_task(worker, spec, env, level):
    _init_worker(env, level)
    return call_safely(worker, spec)


# -- the batch -------------------------------------------------------------------------------
def load_report(path: Path) -> dict:
    """An earlier report (for --resume); one-line errors."""
    import json
    try:
        report = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: cannot resume from it: {e}") from None
    if not isinstance(report, dict) or not isinstance(report.get("runs"), list):
        raise UserError(f"{path}: cannot resume from it: not an eval report (no `runs` list)")
    return report


def write_report(path: Path, report: dict) -> None:
    """Writes atomically (common/jsonio.write_json)."""
    write_json(path, report, indent=1)


def evaluate(specs: Iterable[dict], worker: Callable[[dict], dict], *, workers: int = 1,
             engine: str = "process", ray_address: str = "local", out: Path | None = None,
             resume: bool = False, command: list[str] | None = None, progress: bool = True,
             describe: Callable[[dict, dict], str] | None = None, in_process: bool = False) -> dict:
    """Runs every spec through `worker` and returns the report (see the module docstring);
    with `out`, the report is written after every finished run. The process engine runs
    `workers` spawned processes, each replaced after TASKS_PER_WORKER runs (also for one
    worker: a run's leftovers do not pile up in this process); `in_process=True` runs the
    specs here, one after the other (tests, debugging). `describe(spec, row)` makes the
    one-line log of a finished run."""
    if engine not in ENGINES:
        raise UserError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    specs = [dict(s) for s in specs]
    keys = [spec_key(s) for s in specs]
    if len(set(keys)) != len(keys):
        raise UserError("the batch names the same run twice (same scenario, seed and options)")
    done: dict[str, dict] = {}
    if resume and out is not None:
        for row in load_report(out).get("runs", []):
            spec = row.get("spec")
            if isinstance(spec, dict):
                done[spec_key(spec)] = row
    report = {"engine": engine, "workers": workers, "command": list(command or []), "runs": []}
    if engine == "ray":
        report["ray_version"] = ray_version()
        report["ray_address"] = ray_address
    rows: list[dict | None] = [done.get(k) for k in keys]
    todo = [i for i, r in enumerate(rows) if r is None]
    if resume and done:
        log.info("resuming: %d of %d runs already in %s", len(specs) - len(todo), len(specs), out)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", disable=None, dynamic_ncols=True)

    def flush():
        report["runs"] = [r for r in rows if r is not None]
        report["wall_time"] = time.perf_counter() - t0
        if out is not None:
            write_report(out, report)

    def on_row(j: int, row: dict) -> None:
        i = todo[j]
        head = {"scenario": specs[i].get("scenario"), "seed": specs[i].get("seed"), "spec": specs[i]}
        rows[i] = {**head, **{k: v for k, v in row.items() if k not in head}}
        line = describe(specs[i], row) if describe else f"{specs[i].get('scenario')} seed {specs[i].get('seed')}"
        if row.get("runner_error"):
            line += f": {row['runner_error']}"
        if bar is not None:
            bar.update(1)
            bar.write(line) if not bar.disable else log.info("%s", line)
        else:
            log.info("%s", line)
        flush()

    pending = [specs[i] for i in todo]
    level = logging.getLogger().getEffectiveLevel()
    try:
        if not pending:
            pass
        elif engine == "ray":
            _run_ray(worker, pending, on_row, workers=workers, address=ray_address, level=max(level, logging.WARNING))
        elif in_process:
            _run_serial(worker, pending, on_row)
        else:
            _run_process(worker, pending, on_row, workers=workers, level=max(level, logging.WARNING))
    finally:
        if bar is not None:
            bar.close()
        flush()
    return report
