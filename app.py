#!/usr/bin/env python3
"""Command line: list, run and record scenarios, render, retrieve, perceive, evaluate.

Each command group is a module of cli/ with `register(subparsers)`; that function adds its
sub-commands with `set_defaults(func=handler)`, and `handler(args) -> int` returns the exit
code.

Error policy (docs/errors.md), one line on stderr in every case:
- Errors a user can cause (bad names, files, values; invalid UTF-8 on the command line; a
  `--record` path that is a file) are `UserError`: `error: <message>`, exit code 2.
- Anything unexpected: `error: <ExceptionType>: <first line> (traceback in <log>)`, exit
  code 1; the full traceback goes to `<--record DIR>/traceback.log` when the command has a
  record directory, else to `out/logs/app-<UTC time>-<pid>.log`.
- Ctrl-C (SIGINT) and SIGTERM end a run cleanly: the run writes what it recorded (summary
  `"status": "interrupted"`), then `error: interrupted by SIGINT|SIGTERM[; partial results
  in DIR]`, exit code 130.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

from common.errors import UserError
from common.paths import REPO
from common.validation import one_line

# Modules contributing sub-commands, in the order they appear in --help.
COMMAND_MODULES = [
    "cli.scenarios",
    "cli.calibrate",
    "cli.retrieve",
    "cli.datasets",
    "cli.vlm",
    "cli.fetch",
    "cli.eval",
]

LOG_DIR = REPO / "out" / "logs"
EXIT_USER_ERROR, EXIT_UNEXPECTED, EXIT_INTERRUPTED = 2, 1, 130


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so a run ends like on Ctrl-C (every run catches
    KeyboardInterrupt, writes what it recorded, and re-raises)."""


def _on_sigterm(signum, frame):
    raise Terminated("SIGTERM")


def check_argv(argv: list[str]) -> None:
    """Arguments that are not valid UTF-8 reach Python with surrogate escapes; refuse them."""
    for i, arg in enumerate(argv, start=1):
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            raw = os.fsencode(arg) if isinstance(arg, str) else arg
            raise UserError(f"command-line argument {i} is not valid UTF-8: {raw!r}") from None


def check_record_dir(args) -> None:
    """`--record DIR` must be a directory or creatable as one (before anything is built)."""
    record = getattr(args, "record", None)
    if not record:
        return
    path = Path(record)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                what = "is a file, not a directory" if p == path else f"is inside {p}, which is a file"
                raise UserError(f"--record {record}: {what}")
            return


def write_traceback(exc: BaseException, args, argv) -> Path | None:
    """The full traceback of `exc`: in the command's record directory (traceback.log) when
    there is one, else out/logs/app-<UTC time>-<pid>.log. Returns the file (None if no
    place could be written)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    candidates = []
    record = getattr(args, "record", None) if args is not None else None
    if record:
        candidates.append(Path(record) / "traceback.log")
    candidates.append(LOG_DIR / f"app-{stamp}-{os.getpid()}.log")
    text = (f"app.py {' '.join(map(repr, argv))}\n{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}\n\n"
            + "".join(traceback.format_exception(exc)))
    for path in candidates:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, errors="backslashreplace")
            return path
        except OSError:
            continue
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="app.py", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def _run(argv: list[str], state: dict) -> int:
    check_argv(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    state["args"] = args
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    check_record_dir(args)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    state: dict = {"args": None}
    installed, previous = False, None
    if threading.current_thread() is threading.main_thread():
        previous, installed = signal.signal(signal.SIGTERM, _on_sigterm), True
    try:
        return _run(argv, state)
    except UserError as e:
        print(f"error: {one_line(e)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as e:
        where = getattr(e, "partial_results", None)
        name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        print(f"error: interrupted by {name}" + (f"; partial results in {where}" if where else ""),
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # noqa: BLE001 - the top-level policy: one line, traceback to a file
        path = write_traceback(e, state["args"], argv)
        first = one_line(str(e).strip().splitlines()[0]) if str(e).strip() else ""
        where = f"traceback in {path}" if path else "no traceback file could be written"
        print(f"error: {type(e).__name__}" + (f": {first}" if first else "") + f" ({where})", file=sys.stderr)
        return EXIT_UNEXPECTED
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
