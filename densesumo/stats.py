"""Intervals for the figures densesumo reports: shares of episodes (Wilson) and means over episodes; two policies
on the same seeds (the seeds one wins alone, the sign test on them, and the difference of their rates)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z95 = 1.96


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial proportion k / n ((nan, nan) for n = 0)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(values: Sequence[float], z: float = Z95) -> tuple[float, float]:
    """Normal 95 % interval of the mean of ``values`` (independent episodes)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return (math.nan, math.nan)
    half = z * float(v.std(ddof=1)) / math.sqrt(v.size)
    m = float(v.mean())
    return (m - half, m + half)


def paired_wins(a: dict, b: dict) -> tuple[int, int]:
    """Two policies' successes keyed alike (by seed): how many keys both have that ``a`` wins and ``b`` loses, and
    the other way round."""
    common = a.keys() & b.keys()
    return sum(a[k] and not b[k] for k in common), sum(b[k] and not a[k] for k in common)


def sign_test(plus: int, minus: int) -> float:
    """Exact two-sided sign test: P(a split at least as uneven as ``plus``/``minus`` | each side ½)."""
    n = plus + minus
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(plus, minus) + 1))
    return min(1.0, 2 * tail / 2 ** n)


def paired_difference(plus: int, minus: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The difference of two policies' rates over ``n`` paired episodes, ``plus`` won by the first alone and
    ``minus`` by the second: ``(plus - minus) / n`` and the half-width of its normal 95 % interval (the per-seed
    differences, each −1, 0 or +1, as the sample; nan for fewer than two pairs)."""
    if n < 2:
        return ((plus - minus) / n if n else math.nan, math.nan)
    d = (plus - minus) / n
    var = max(0.0, (plus + minus - n * d * d) / (n - 1))
    return d, z * math.sqrt(var / n)
