"""Intervals and tests for the rates the benchmarks and reports print.

- `wilson(k, n)`: the two-sided 95 % Wilson score interval of a proportion k/n (the same
  numbers as scipy.stats.binomtest(k, n).proportion_ci(method="wilson")). It is the
  interval every printed rate carries: 98/100 is [93.0, 99.4] %, 5/5 is [56.6, 100] %.
- `rate(k, n)`: the one formatter, "98/100 = 98.0 % [93.0, 99.4]".
- `upper_bound(k, n)`: the exact one-sided (Clopper-Pearson) 95 % upper confidence bound of
  a proportion, for claims of the form "at most x %": 0 wrong out of 73 only shows <= 4.0 %,
  and showing <= 2 % with no error takes 149 trials (`trials_needed`).
- `mcnemar(a, b)`: the exact paired McNemar test for two settings run on the same seeds:
  the two-sided exact binomial test (p = 1/2) on the discordant pairs.

n = 0 (nothing measured): the interval is the whole [0, 1], the upper bound is 1, the
formatter prints "0/0 = n/a", and McNemar without discordant pairs has p = 1.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import beta, binomtest, norm

CONFIDENCE = 0.95


def _check(k: int, n: int) -> None:
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"a proportion needs 0 <= k <= n, got {k}/{n}")


def wilson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The two-sided Wilson score interval of k successes in n trials, as fractions;
    (0, 1) for n = 0."""
    _check(k, n)
    if n == 0:
        return 0.0, 1.0
    z = norm.ppf(0.5 + confidence / 2.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # At k = 0 or k = n the formula's bound is the endpoint itself, up to rounding.
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def upper_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """The exact (Clopper-Pearson) one-sided upper confidence bound of a proportion with k
    events in n trials: the p at which seeing at most k events has probability
    1 - confidence. 1 for n = 0 or k = n."""
    _check(k, n)
    if k == n:
        return 1.0
    return float(beta.ppf(confidence, k + 1, n - k))


def trials_needed(bound: float, *, k: int = 0, confidence: float = CONFIDENCE) -> int:
    """The fewest trials with k events whose exact upper bound is at most `bound`."""
    if not 0.0 < bound < 1.0:
        raise ValueError(f"bound must be in (0, 1), got {bound}")
    n = k + 1
    while upper_bound(k, n, confidence) > bound:
        n += 1
    return n


def pct(x: float) -> str:
    """A fraction as a percentage with one decimal, "100" and "0" without one."""
    v = 100.0 * x
    return f"{v:.0f}" if v in (0.0, 100.0) else f"{v:.1f}"


def interval(k: int, n: int) -> str:
    """"[93.0, 99.4]": the Wilson interval in percent; "" for n = 0."""
    if n == 0:
        return ""
    low, high = wilson(k, n)
    return f"[{pct(low)}, {pct(high)}]"


def rate(k: int, n: int) -> str:
    """"98/100 = 98.0 % [93.0, 99.4]" (Wilson 95 %); "0/0 = n/a" for n = 0."""
    _check(k, n)
    if n == 0:
        return "0/0 = n/a"
    return f"{k}/{n} = {100.0 * k / n:.1f} % {interval(k, n)}"


def rate_of(flags: Sequence[bool] | Sequence[object]) -> str:
    """`rate` of the truthy items."""
    return rate(sum(1 for f in flags if f), len(flags))


@dataclass(frozen=True)
class McNemar:
    """Paired outcomes of settings a and b on the same seeds."""

    only_a: int  # seeds where a succeeded and b failed
    only_b: int  # seeds where b succeeded and a failed
    both: int
    neither: int
    p_value: float  # exact two-sided; 1 without discordant pairs

    def __str__(self) -> str:
        return f"McNemar exact p = {self.p_value:.3g} (only first {self.only_a}, only second {self.only_b})"


def mcnemar_counts(only_a: int, only_b: int, *, both: int = 0, neither: int = 0) -> McNemar:
    """The exact McNemar test from the discordant counts."""
    if min(only_a, only_b, both, neither) < 0:
        raise ValueError("counts must be >= 0")
    d = only_a + only_b
    p = 1.0 if d == 0 else float(binomtest(only_a, d, 0.5).pvalue)
    return McNemar(only_a=only_a, only_b=only_b, both=both, neither=neither, p_value=min(p, 1.0))


def mcnemar(a: Sequence[bool], b: Sequence[bool]) -> McNemar:
    """The exact McNemar test of paired success flags (a[i] and b[i] on the same seed)."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    pairs = [(bool(x), bool(y)) for x, y in zip(a, b)]
    return mcnemar_counts(sum(x and not y for x, y in pairs), sum(y and not x for x, y in pairs),
                          both=sum(x and y for x, y in pairs), neither=sum(not x and not y for x, y in pairs))


def upper_bound_table(n_max: int, confidence: float = CONFIDENCE):
    """`upper_bound(k, n)` for every 0 <= k <= n <= n_max as an (n_max+1) x (n_max+1) numpy
    array indexed [n, k] (1 where k >= n), for vectorised searches."""
    n, k = np.meshgrid(np.arange(n_max + 1), np.arange(n_max + 1), indexing="ij")
    table = np.ones((n_max + 1, n_max + 1))
    ok = k < n
    table[ok] = beta.ppf(confidence, k[ok] + 1, n[ok] - k[ok])
    return table
