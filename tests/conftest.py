import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "plugins"))

from skip_policy import skip_is_for_a_missing_package  # noqa: E402

pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def shipped_runs(tmp_path_factory):
    """The slow tests' runs of the shipped tasks on both backends, made together on first use
    (``tests/plugins/shipped_runs.py``)."""
    from shipped_runs import run_all

    return run_all(tmp_path_factory.mktemp("shipped"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A skip for a missing package fails the test (see ``tests/plugins/skip_policy.py``)."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and isinstance(report.longrepr, tuple):
        reason = str(report.longrepr[2])
        if skip_is_for_a_missing_package(reason):
            report.outcome = "failed"
            report.longrepr = f"skipped for a missing package, which the test extra must install: {reason}"
