"""Limits on the command line's numeric options: one check per kind of value, each a
one-line UserError naming the flag, the value and the allowed range (common/validation.py's
integer / number checks, with the flag in place of the file)."""
from __future__ import annotations

from common.validation import integer, number

SEED_MAX = 2**32 - 1          # numpy's and Drake's generators take any uint32
DURATION_MAX_S = 3600.0       # one simulated hour
MAX_STEPS_MAX = 1000          # agent decisions per Fetch episode
COUNT_MAX = 1_000_000         # images, episodes, seeds per run


def check_int(value, flag: str, *, lo: int, hi: int) -> int | None:
    """`value` (None passes) must be an int (not a bool) in [lo, hi]."""
    return None if value is None else integer(value, file=flag, field="", lo=lo, hi=hi)


def check_float(value, flag: str, *, lo: float, hi: float, lo_open: bool = False) -> float | None:
    """`value` (None passes) must be a finite number in [lo, hi] ((lo, hi] with lo_open)."""
    return None if value is None else number(value, file=flag, field="", lo=lo, hi=hi, lo_open=lo_open)


def check_seed(value, flag: str = "--seed") -> int | None:
    return check_int(value, flag, lo=0, hi=SEED_MAX)


def check_duration(value, flag: str = "--duration") -> float | None:
    return check_float(value, flag, lo=0.0, hi=DURATION_MAX_S, lo_open=True)


def check_count(value, flag: str, *, hi: int = COUNT_MAX) -> int | None:
    return check_int(value, flag, lo=1, hi=hi)
