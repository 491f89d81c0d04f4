"""rpo_framework.pools.stop_pool and the evaluations' pool: an interrupt ends it at once."""

from __future__ import annotations

import time

import pytest

from rpo_framework.evaluation.single_step import run_pool


def test_an_interrupt_stops_the_running_workers_instead_of_waiting_for_them():
    got = []

    def take(result):
        got.append(result)
        raise KeyboardInterrupt  # what Ctrl-C or rpo's SIGTERM handler raises while a long trial runs

    t = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run_pool(time.sleep, [0.2, 60.0, 60.0], workers=2, take=take)
    assert got == [None]
    assert time.perf_counter() - t < 30.0  # not the 60 s of the trial still running


def test_a_pool_that_is_not_interrupted_returns_every_result():
    got = []
    run_pool(abs, [-1, -2, -3], workers=2, take=got.append)
    assert sorted(got) == [1, 2, 3]
