"""A process pool that loses no task when a worker dies: the runner of `app.py eval`
(common/evaluation.py) and of the Fetch dataset generator (diagrams/fetch/dataset.py).

`run_pool(fn, items, workers=N)` runs `fn(item)` for every item in N spawned processes and
yields `(index, result)` as each finishes (`in_order` puts them back in item order). Each
worker runs one task at a time, sent to it over its own pipe, so the pool always knows
which task a worker is executing:

- A worker that dies (killed by the OS for memory, a segfault in a native library, an
  `os._exit`) is replaced by a fresh process. Only the task it was executing is affected:
  it is run again once (RETRIES; runs are deterministic, so a retry is safe), and if it
  dies again its result is a `Lost` naming the death ("worker died (signal 9: SIGKILL)").
  Every other task, waiting or running elsewhere, goes on untouched.
- A worker is replaced after `tasks_per_worker` tasks, so what a task leaves behind in its
  process (memory held by native libraries) does not pile up.
- An exception raised by `fn` is an application error, not a death: it is re-raised in the
  caller (as ProcessPoolExecutor does), and the pool stops. Workers that want one failed
  task to be a result catch their own exceptions (common/evaluation.call_safely).

`test_kill_point(key)` is for the runner's own tests: a worker calls it with its task's
key and it kills the worker's process when the environment names that key (TEST_KILL_KEY,
optionally once: TEST_KILL_ONCE names a marker file).
"""
from __future__ import annotations

import logging
import os
import signal
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import wait

log = logging.getLogger(__name__)

# How many times a task whose worker died is run again before it is given up as Lost.
RETRIES = 1
# Workers in a row that die before taking their first task: the environment is broken
# (an initializer or an import that fails), so the pool stops rather than respawn forever.
MAX_START_FAILURES = 3
# Seconds a retiring worker gets to exit after it is told to, before it is terminated.
RETIRE_TIMEOUT = 30.0

TEST_KILL_KEY = "VLMSIM_TEST_KILL_KEY"
TEST_KILL_ONCE = "VLMSIM_TEST_KILL_ONCE"


@dataclass(frozen=True)
class Lost:
    """The result of a task whose worker died on every attempt."""
    error: str      # "worker died (signal 9: SIGKILL)"
    attempts: int


def death_message(exitcode: int | None) -> str:
    """What a worker's exit code says: the signal that ended it, or its exit status."""
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        return f"worker died (signal {-exitcode}: {name})"
    if exitcode is None:
        return "worker died"
    return f"worker died (exit code {exitcode})"


def test_kill_point(key: str) -> None:
    """Tests only: kills this process with SIGKILL when $VLMSIM_TEST_KILL_KEY equals `key`;
    with $VLMSIM_TEST_KILL_ONCE (a file path) only if that file does not exist yet (it is
    created first, so the retry runs clean)."""
    if os.environ.get(TEST_KILL_KEY) != key:
        return
    marker = os.environ.get(TEST_KILL_ONCE)
    if marker:
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return
    os.kill(os.getpid(), signal.SIGKILL)


class _RemoteError(Exception):
    """An exception of a worker that does not pickle: its type, message and traceback."""


def _worker_main(conn, fn, initializer, initargs) -> None:
    try:
        if initializer is not None:
            initializer(*initargs)
        conn.send(("ready", os.getpid(), None))
        while True:
            task = conn.recv()
            if task is None:
                break
            i, item = task
            try:
                msg = ("done", i, fn(item))
            except Exception as e:  # noqa: BLE001 - re-raised in the caller
                msg = ("raised", i, (e, traceback.format_exc()))
            try:
                conn.send(msg)
            except Exception as e:  # noqa: BLE001 - a result or an exception that does not pickle
                conn.send(("raised", i, (_RemoteError(f"{type(e).__name__}: {e}"), traceback.format_exc())))
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        pass  # Ctrl-C reaches the whole process group; the caller cleans up
    finally:
        conn.close()


class _Worker:
    def __init__(self, ctx, fn, initializer, initargs):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, fn, initializer, initargs))
        self.proc.start()
        child.close()
        self.ready = False
        self.task: int | None = None
        self.done = 0


def run_pool(fn: Callable, items: Iterable, *, workers: int, tasks_per_worker: int = 8,
             initializer: Callable | None = None, initargs: tuple = (), env: dict[str, str] | None = None,
             retries: int = RETRIES) -> Iterator[tuple[int, object]]:
    """Yields `(index, fn(items[index]))` for every item as it finishes, or `(index, Lost)`
    for a task whose worker died `retries + 1` times (module docstring). `fn`, the items
    and the results cross process boundaries (they pickle; `fn` and `initializer` by
    name). `env` is set in each worker's environment before it starts (so before it
    imports anything). Closing the generator (or an exception in the caller) ends every
    worker."""
    items = list(items)
    queue = deque(range(len(items)))
    attempts = [0] * len(items)
    ctx = get_context("spawn")  # a fresh interpreter: no forked Drake/torch/VTK state
    live: list[_Worker] = []
    retiring: list[_Worker] = []
    start_failures = 0

    def spawn() -> _Worker:
        saved = {k: os.environ.get(k) for k in (env or {})}
        os.environ.update(env or {})
        try:
            return _Worker(ctx, fn, initializer, initargs)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def assign(w: _Worker) -> None:
        if w.task is None and queue:
            w.task = queue.popleft()
            try:
                w.conn.send((w.task, items[w.task]))
            except (BrokenPipeError, OSError):
                pass  # it died; its sentinel says so

    def retire(w: _Worker) -> None:
        live.remove(w)
        try:
            w.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        retiring.append(w)

    try:
        for _ in range(min(workers, len(items))):
            live.append(spawn())
        for w in live:
            assign(w)
        while live:
            ready = set(wait([w.conn for w in live] + [w.proc.sentinel for w in live]))
            for w in list(live):
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                dead = False
                try:
                    while w.conn.poll():
                        kind, i, payload = w.conn.recv()
                        if kind == "ready":
                            w.ready, start_failures = True, 0
                        elif kind == "done":
                            w.task, w.done = None, w.done + 1
                            yield i, payload
                        else:
                            exc, text = payload
                            exc.add_note(f"in worker {w.proc.pid}, task {i}:\n{text}")
                            raise exc
                except (EOFError, OSError):
                    dead = True
                if dead or not w.proc.is_alive():
                    w.proc.join()
                    live.remove(w)
                    w.conn.close()
                    why = death_message(w.proc.exitcode)
                    if not w.ready:
                        start_failures += 1
                        if start_failures >= MAX_START_FAILURES:
                            raise RuntimeError(f"{MAX_START_FAILURES} workers in a row died before their first "
                                               f"task ({why}); see the errors above")
                    if w.task is not None and not w.ready:
                        queue.appendleft(w.task)  # it never started: not an attempt
                    elif w.task is not None:
                        attempts[w.task] += 1
                        if attempts[w.task] <= retries:
                            log.warning("%s running task %d; running it again", why, w.task)
                            queue.appendleft(w.task)
                        else:
                            log.warning("%s running task %d, %d times; giving it up", why, w.task, attempts[w.task])
                            yield w.task, Lost(why, attempts[w.task])
                    if queue:
                        live.append(spawn())
                        assign(live[-1])
                    continue
                if w.task is None:
                    if w.done >= tasks_per_worker and queue:
                        retire(w)
                        live.append(spawn())
                        assign(live[-1])
                    elif queue:
                        assign(w)
                    else:
                        retire(w)
            for w in list(retiring):
                if not w.proc.is_alive():
                    w.proc.join()
                    w.conn.close()
                    retiring.remove(w)
    finally:
        for w in live:
            w.proc.terminate()
        for w in retiring:
            w.proc.join(RETIRE_TIMEOUT)
            if w.proc.is_alive():
                w.proc.terminate()
        for w in live + retiring:
            w.proc.join()
            w.conn.close()


def in_order(results: Iterable[tuple[int, object]]) -> Iterator[object]:
    """The results of `run_pool` in item order (each held until those before it arrive)."""
    held: dict[int, object] = {}
    nxt = 0
    for i, r in results:
        held[i] = r
        while nxt in held:
            yield held.pop(nxt)
            nxt += 1
