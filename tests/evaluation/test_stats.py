"""The benchmark intervals against scipy: Wilson for rates, Student's t for means."""

import math

import numpy as np
import pytest
from scipy import stats

from rpo_framework.evaluation.stats import mean_ci, wilson_interval

KN = [(0, 1), (1, 1), (0, 5), (5, 5), (2, 5), (0, 20), (20, 20), (1, 20), (19, 20), (7, 13),
      (0, 100), (100, 100), (37, 100), (3, 1000), (500, 1000)]


@pytest.mark.parametrize("k,n", KN)
@pytest.mark.parametrize("confidence", [0.95, 0.9, 0.99])
def test_wilson_matches_scipy(k, n, confidence):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    lo, hi = wilson_interval(k, n, confidence)
    assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_at_the_ends_and_without_trials():
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(0, 10)[1] > 0.2  # not a point at 0
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(10, 10)[0] < 0.8
    assert wilson_interval(0, 0) == (0.0, 1.0)  # no trials: nothing known
    for bad in [(-1, 5), (6, 5), (0, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(*bad)
    with pytest.raises(ValueError):
        wilson_interval(1, 2, confidence=1.0)


SAMPLES = {
    "two": [1.0, 2.0],
    "three": [0.3, 0.1, 0.7],
    "five": [2.5, 3.1, 2.9, 3.7, 2.2],
    "ten": list(np.random.default_rng(0).normal(4.0, 1.5, 10)),
    "hundred": list(np.random.default_rng(1).exponential(2.0, 100)),
    "constant": [1.5, 1.5, 1.5],
}


@pytest.mark.parametrize("name", sorted(SAMPLES))
@pytest.mark.parametrize("confidence", [0.95, 0.8])
def test_mean_ci_matches_student_t(name, confidence):
    x = np.asarray(SAMPLES[name])
    m, half = mean_ci(list(x), confidence)
    assert m == pytest.approx(x.mean(), rel=1e-12)
    sem = x.std(ddof=1) / math.sqrt(len(x))
    if sem == 0:
        assert half == 0.0
        return
    lo, hi = stats.t.interval(confidence, len(x) - 1, loc=x.mean(), scale=sem)
    assert m - half == pytest.approx(lo, rel=1e-10) and m + half == pytest.approx(hi, rel=1e-10)


def test_mean_ci_is_wider_than_the_normal_approximation_at_small_n():
    m, half = mean_ci([1.0, 2.0])  # t with 1 dof: 12.71 standard errors, not 1.96
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * 0.5, rel=1e-12) and half > 6.0
    _, half_large = mean_ci(list(np.random.default_rng(2).normal(0, 1, 5000)))
    assert half_large == pytest.approx(1.96 / math.sqrt(5000), rel=0.05)


def test_mean_ci_leaves_out_missing_values():
    assert mean_ci([1.0, None, float("nan"), 3.0, float("inf")]) == mean_ci([1.0, 3.0])
    m, half = mean_ci([2.0])
    assert m == 2.0 and math.isnan(half)  # one value says nothing of the spread
    assert all(math.isnan(v) for v in mean_ci([]))
    assert all(math.isnan(v) for v in mean_ci([None, float("nan")]))
