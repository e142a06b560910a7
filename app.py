#!/usr/bin/env python3
"""Command line: list, run and record scenarios, render, retrieve, perceive, evaluate.

Each command group lives in its own module with `register(subparsers)`; that function adds
its sub-commands with `set_defaults(func=handler)`, and `handler(args) -> int` returns the
exit code. Errors a user can cause (bad names, bad files, bad values) are raised as
`UserError` and end in one line on stderr, exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from common.errors import UserError

# Modules contributing sub-commands, in the order they appear in --help.
COMMAND_MODULES = [
    "diagrams.cli",
    "diagrams.g1.cli",
    "rag.cli",
    "vlm.cli",
    "diagrams.fetch.cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="app.py", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
