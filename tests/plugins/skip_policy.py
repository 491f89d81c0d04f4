"""Which skips the suite allows: a skip for hardware the machine lacks (a render device, a
GPU) is fine; a skip for a missing Python package means a broken install (the test extra
brings every package the project ships), and the suite's conftest turns it into a failure."""

import re

MISSING_PACKAGE = re.compile(r"could not import|No module named|is not installed|not available", re.I)
HARDWARE = re.compile(r"\b(GPU|CUDA|render(ing)? device|Vulkan|display)\b", re.I)


def skip_is_for_a_missing_package(reason: str) -> bool:
    return bool(MISSING_PACKAGE.search(reason)) and not HARDWARE.search(reason)
