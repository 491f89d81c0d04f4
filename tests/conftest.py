import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "plugins"))

pytest_plugins = ["pytester"]

#: A skip whose reason says a Python package is missing. The test extra installs every
#: package the project ships (simulators, Ray, safetensors), so such a skip means a broken
#: install, and it fails the run instead of passing silently. Skips for hardware the
#: machine lacks (a render device, a GPU) are still allowed.
MISSING_PACKAGE = re.compile(r"could not import|No module named|is not installed|not available", re.I)
HARDWARE = re.compile(r"\b(GPU|CUDA|render(ing)? device|Vulkan|display)\b", re.I)


def skip_is_for_a_missing_package(reason: str) -> bool:
    return bool(MISSING_PACKAGE.search(reason)) and not HARDWARE.search(reason)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and isinstance(report.longrepr, tuple):
        reason = str(report.longrepr[2])
        if skip_is_for_a_missing_package(reason):
            report.outcome = "failed"
            report.longrepr = (f"skipped for a missing package, which the test extra must install: {reason}")
