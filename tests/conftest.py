import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "plugins"))

from skip_policy import skip_is_for_a_missing_package  # noqa: E402

pytest_plugins = ["pytester"]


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
