"""Small statistics for benchmark tables: intervals that hold at the small sample sizes
of the benchmarks (tens of trials), checked against scipy in
``tests/evaluation/test_stats.py``."""

from __future__ import annotations

import math
from typing import Sequence

from scipy import stats as _stats


def _check_confidence(confidence: float) -> float:
    confidence = float(confidence)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), not {confidence}")
    return confidence


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate ``successes / n`` (as fractions).

    The same interval as ``scipy.stats.binomtest(successes, n).proportion_ci(confidence,
    method="wilson")``; it stays inside [0, 1] and is not empty at 0 or n successes. With
    no trials nothing is known: ``(0.0, 1.0)``.
    """
    confidence = _check_confidence(confidence)
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return (0.0, 1.0)
    z = float(_stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    lo, hi = c - h, c + h
    # exact at the ends (rounding would otherwise leave ~1e-17 off 0 or 1)
    return (0.0 if successes == 0 else max(0.0, lo), 1.0 if successes == n else min(1.0, hi))


def mean_ci(values: Sequence[float | None], confidence: float = 0.95) -> tuple[float, float]:
    """Mean of the finite values and the half-width of its Student-t interval.

    The half-width is ``t_{n-1} * s / sqrt(n)`` with ``t_{n-1}`` the ``(1 + confidence) / 2``
    quantile of Student's t with ``n - 1`` degrees of freedom and ``s`` the sample standard
    deviation: ``mean -/+ half`` is ``scipy.stats.t.interval(confidence, n - 1, mean,
    s / sqrt(n))``. ``None`` and non-finite values are left out; with no values both are
    ``nan``, with one value the half-width is ``nan`` (one value says nothing of the spread).
    """
    confidence = _check_confidence(confidence)
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    n = len(vals)
    if n == 0:
        return (float("nan"), float("nan"))
    m = math.fsum(vals) / n
    if n < 2:
        return (m, float("nan"))
    var = math.fsum((v - m) ** 2 for v in vals) / (n - 1)
    t = float(_stats.t.ppf(0.5 + confidence / 2, n - 1))
    return (m, t * math.sqrt(var / n))
