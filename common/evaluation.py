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
  runs         one object per run, in spec order: the spec's fields, then the row's
  wall_time    seconds from the start of the batch to the last row
  summary      (added by app.py eval when the batch ends) `success_summary(runs)`: success
               counts overall and per scenario with their Wilson 95 % intervals, over
               the scored rows (runner errors and agent_unavailable counted beside them)
It is rewritten (atomically) after every finished run, so an interrupted batch keeps every
row it finished.

A row is a result or a runner error. A run whose simulation failed (the robot fell, the
episode hit its step limit, the physics diverged: `success: false`, the summary's `status`
and `error`) is a result. A row with `runner_error` (and `success: false`) is one the
runner could not get: the worker raised (the exception's first line), or the worker's
process died on every attempt ("worker died (signal 9: SIGKILL), 2 attempts"; a run whose
worker dies is run once more, common/pool.py; on Ray, Ray retries it). `resume=True` keeps
the results already in the report (matched by `spec_key`) and runs every other spec again,
those with a runner error included, and Fetch episodes whose agent's server never answered
(`agent_unavailable`: not a result of the agent).
"""
from __future__ import annotations

import ipaddress
import logging
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from functools import partial
from pathlib import Path

from common.errors import UserError
from common.jsonio import to_jsonable, write_json
from common.pool import (
    RETRIES,
    TEST_KILL_KEY,
    TEST_KILL_ONCE,
    Lost,
    run_pool,
    test_kill_point,
)

log = logging.getLogger(__name__)

ENGINES = ("process", "ray")
# Runs per worker process before it is replaced by a fresh one: a G1 run leaves ~180 MB
# behind in its process (two pool workers reached 12 GB each after ~70 runs and the
# machine swapped); a fresh worker costs one model load (~15 s) per this many runs.
# (Ray: max_calls; the process engine: common/pool.py's tasks_per_worker.)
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
def lost_row(lost: Lost) -> dict:
    """The row of a run whose worker died on every attempt (common/pool.py)."""
    return split_timing({"success": False, "runner_error": f"{lost.error}, {lost.attempts} attempts"})


def _pool_task(worker: Callable[[dict], dict], spec: dict) -> dict:
    """One run in a pool or Ray worker: the test-only kill point, then `call_safely`."""
    test_kill_point(spec_key(spec))
    return call_safely(worker, spec)


def _run_serial(worker, specs, on_row):
    for i, spec in enumerate(specs):
        on_row(i, call_safely(worker, spec))


def _run_process(worker, specs, on_row, *, workers: int, level: int):
    """Spawned workers (common/pool.py), each replaced after TASKS_PER_WORKER runs; a run
    whose worker died is run again once, then recorded as lost, and no other run is
    touched."""
    env = thread_env(workers)
    for i, out in run_pool(partial(_pool_task, worker), specs, workers=workers, tasks_per_worker=TASKS_PER_WORKER,
                           initializer=_init_worker, initargs=(env, level), env=env):
        on_row(i, lost_row(out) if isinstance(out, Lost) else out)


def ray_version() -> str:
    try:
        import ray
    except ImportError:
        raise UserError("--ray: Ray is not installed (the project's cluster extra): "
                        "pip install -e '.[cluster]'") from None
    return ray.__version__


def _ray_error(e: Exception) -> str:
    """A Ray failure as a row's runner_error: the worker's own exception (RayTaskError), or
    the system failure that remained after the retries (a worker or node that died)."""
    import ray.exceptions

    if isinstance(e, ray.exceptions.RayTaskError) and not isinstance(e.cause, ray.exceptions.RayError | None):
        text = str(e.cause).strip()
        return f"{type(e.cause).__name__}" + (f": {text.splitlines()[0]}" if text else "")
    text = str(e).strip()
    return f"worker died ({type(e).__name__}" + (f": {text.splitlines()[0][:200]}" if text else "") + ")"


def _ray_init(address: str, workers: int, runtime_env: dict, level: int) -> None:
    import ray

    quiet = {"logging_level": logging.WARNING, "log_to_driver": level <= logging.DEBUG}
    if address == "local":
        # A local instance of `workers` CPUs; the driver's modules are importable in the
        # workers because they start in this working directory (the repository).
        ray.init(num_cpus=workers, include_dashboard=False, runtime_env=runtime_env, **quiet)
        return
    host = address.rpartition(":")[0].strip("[]")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    # A cluster on this machine's loopback (its nodes started with --node-ip-address
    # 127.0.0.2 and up): this driver attaches to the head's node.
    node = {"_node_ip_address": host} if loopback else {}
    try:
        ray.init(address=address, runtime_env=runtime_env, **node, **quiet)
    except (ConnectionError, RuntimeError) as e:
        cause, auth = e, False
        while cause is not None:  # the authentication error is a cause, or only in a cause's text
            auth = auth or isinstance(cause, ray.exceptions.AuthenticationError) or "InvalidAuthToken" in str(cause)
            cause = cause.__cause__ or cause.__context__
        hint = (f"the cluster refused this client's token (RAY_AUTH_MODE={os.environ.get('RAY_AUTH_MODE', 'unset')}); "
                "set RAY_AUTH_MODE=token and the cluster's token (RAY_AUTH_TOKEN, RAY_AUTH_TOKEN_PATH or "
                "~/.ray/auth_token) as on its nodes" if auth else (str(e).strip().splitlines() or [""])[0])
        raise UserError(f"--ray {address}: cannot join the cluster: {hint}") from None


def _run_ray(worker, specs, on_row, *, workers: int, address: str, level: int):
    """One Ray task per run. A task whose worker or node dies is retried by Ray (RETRIES
    times: runs are deterministic by seed); an exception of the run itself is not retried
    (call_safely makes it a row)."""
    import ray

    # The workers import what the driver imports: its own source folders (the repository,
    # a test's folder), not its installed packages (a cluster's machines have their own).
    paths = [p for p in sys.path if p and Path(p).is_dir()
             and not Path(p).resolve().is_relative_to(Path(sys.prefix).resolve())
             and not Path(p).resolve().is_relative_to(Path(sys.base_prefix).resolve())]
    env = {**thread_env(workers), "PYTHONPATH": os.pathsep.join(dict.fromkeys(paths)),
           **{k: os.environ[k] for k in (TEST_KILL_KEY, TEST_KILL_ONCE) if k in os.environ}}
    started = False
    if not ray.is_initialized():
        _ray_init(address, workers, {"env_vars": env}, level)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False,
                            max_calls=TASKS_PER_WORKER)(_ray_task)
        refs = {remote.remote(worker, spec, env, level): i for i, spec in enumerate(specs)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                i = refs.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - a worker or node that died on every attempt
                    row = split_timing({"success": False, "runner_error": _ray_error(e)})
                on_row(i, row)
    finally:
        if started:
            ray.shutdown()


def _ray_task(worker, spec, env, level):
    _init_worker(env, level)
    return _pool_task(worker, spec)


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
    `workers` spawned processes (common/pool.py), each replaced after TASKS_PER_WORKER runs
    (also for one worker: a run's leftovers do not pile up in this process) or when it
    dies; `in_process=True` runs the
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
            if isinstance(spec, dict) and scored(row):
                done[spec_key(spec)] = row
    report = {"engine": engine, "workers": workers, "command": list(command or []), "runs": []}
    if engine == "ray":
        report["ray_version"] = ray_version()
        report["ray_address"] = ray_address
    rows: list[dict | None] = [done.get(k) for k in keys]
    todo = [i for i, r in enumerate(rows) if r is None]
    if resume and out is not None and Path(out).exists():
        log.info("resuming: %d of %d runs already in %s (runs with a runner_error or agent_unavailable are run again)",
                 len(specs) - len(todo), len(specs), out)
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


def scored(row: dict) -> bool:
    """Whether a row counts in a success rate: a result, not a runner error and not a Fetch
    episode whose agent's server never answered (`agent_unavailable`)."""
    return not (row.get("runner_error") or row.get("agent_unavailable"))


def success_summary(runs: list[dict]) -> dict:
    """The report's success counts, overall and per scenario: {"all": {...}, "scenarios":
    {name: {...}}}, each {"successes", "runs", "rate", "wilson95": [low, high],
    "runner_errors", "agent_unavailable"}. `runs` and the rate count scored rows only
    (`scored`); the rows left out are counted beside them (common/stats.wilson; rate None
    and the interval [0, 1] without scored runs)."""
    from common.stats import wilson

    def counts(rs):
        ok = [r for r in rs if scored(r)]
        k, n = sum(1 for r in ok if r.get("success")), len(ok)
        return {"successes": k, "runs": n, "rate": k / n if n else None, "wilson95": list(wilson(k, n)),
                "runner_errors": sum(1 for r in rs if r.get("runner_error")),
                "agent_unavailable": sum(1 for r in rs if r.get("agent_unavailable") and not r.get("runner_error"))}

    names = list(dict.fromkeys(str(r.get("scenario")) for r in runs))
    return {"all": counts(runs),
            "scenarios": {name: counts([r for r in runs if str(r.get("scenario")) == name]) for name in names}}


def summary_lines(summary: dict) -> list[str]:
    """"k/n = x % [low, high] runs succeeded" overall, then one line per scenario when there
    are several (common/stats.rate: Wilson 95 % interval)."""
    from common.stats import rate

    a = summary["all"]
    lines = [f"{rate(a['successes'], a['runs'])} runs succeeded"]
    if len(summary["scenarios"]) > 1:
        lines += [f"  {name}: {rate(s['successes'], s['runs'])}" for name, s in summary["scenarios"].items()]
    return lines
