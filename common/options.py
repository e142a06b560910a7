"""Limits on the command line's numeric options: one check per kind of value, each a
one-line UserError naming the flag, the value and the allowed range."""
from __future__ import annotations

import math

from common.errors import UserError

SEED_MAX = 2**32 - 1          # numpy's and Drake's generators take any uint32
DURATION_MAX_S = 3600.0       # one simulated hour
MAX_STEPS_MAX = 1000          # agent decisions per Fetch episode
COUNT_MAX = 1_000_000         # images, episodes, seeds per run


def check_int(value, flag: str, *, lo: int, hi: int) -> int | None:
    """`value` (None passes) must be an int in [lo, hi]."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{flag}: expected an integer, got {value!r}")
    if not lo <= value <= hi:
        raise UserError(f"{flag} {value}: must be in [{lo}, {hi}]")
    return value


def check_float(value, flag: str, *, lo: float, hi: float, lo_open: bool = False) -> float | None:
    """`value` (None passes) must be a finite number in [lo, hi] ((lo, hi] with lo_open)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{flag}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise UserError(f"{flag} {value}: must be a finite number")
    if value > hi or value < lo or (lo_open and value == lo):
        raise UserError(f"{flag} {value:g}: must be in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return value


def check_seed(value, flag: str = "--seed") -> int | None:
    return check_int(value, flag, lo=0, hi=SEED_MAX)


def check_duration(value, flag: str = "--duration") -> float | None:
    return check_float(value, flag, lo=0.0, hi=DURATION_MAX_S, lo_open=True)


def check_count(value, flag: str, *, hi: int = COUNT_MAX) -> int | None:
    return check_int(value, flag, lo=1, hi=hi)
