"""Value checks shared by the scene vocabulary (:mod:`rpo_framework.scene`) and the task
schema (:mod:`rpo_framework.task`): the pydantic base model of both (unknown keys are
errors, numbers must be finite), finite vectors within bounds, and the refusal of a user's
file that is missing, not a regular file or too large. Their messages are the task file's
(``expected 3 positive numbers``); the schema prefixes each with its YAML path.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from .errors import RpoError


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=False, validate_assignment=False, allow_inf_nan=False)


def _short(v: Any, limit: int = 60) -> str:
    text = repr(v)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _numbers(v: Any, n: int, what: str) -> list[float]:
    """``v`` as ``n`` finite floats, or a ValueError saying ``expected n <what>``."""
    if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__iter__"):
        raise ValueError(f"expected {n} {what}")
    vals = []
    for x in v:
        if isinstance(x, bool):
            raise ValueError(f"expected {n} {what}")
        try:
            vals.append(float(x))
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"expected {n} {what}") from None
        if len(vals) > n:
            break
    if len(vals) != n:
        raise ValueError(f"expected {n} {what}")
    if not all(np.isfinite(vals)):
        raise ValueError(f"expected {n} finite {what} (got {_short(list(v))})")
    return vals


def _within(vals: list[float], lo: float, hi: float, what: str, unit: str = "") -> list[float]:
    bad = [x for x in vals if not lo <= x <= hi]
    if bad:
        raise ValueError(f"{what} must be within [{lo:g}, {hi:g}]{' ' + unit if unit else ''} (got {bad[0]:g})")
    return vals


def _positive_vector(n: int, side_range: tuple[float, float] | None = None, what: str = "each side"):
    def check(v: Any) -> list[float]:
        vals = _numbers(v, n, "positive numbers")
        if not all(x > 0 for x in vals):
            raise ValueError(f"expected {n} positive numbers")
        return _within(vals, *side_range, what, "m") if side_range else vals

    return check


def _vector(n: int, limit: float | None = None, what: str = "each value", unit: str = ""):
    def check(v: Any) -> list[float]:
        vals = _numbers(v, n, "numbers")
        return _within(vals, -limit, limit, what, unit) if limit is not None else vals

    return check



def _os_reason(exc: OSError) -> str:
    if isinstance(exc, PermissionError):
        return "permission denied"
    return exc.strerror or str(exc) or type(exc).__name__


def _check_regular_file(path: Path, max_bytes: int, what: str, missing: str) -> None:
    """Refuse a path that is missing, a directory, not a regular file or larger than
    ``max_bytes``, with one clear message."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RpoError(missing) from None
    except (OSError, ValueError) as exc:
        reason = _os_reason(exc) if isinstance(exc, OSError) else str(exc)
        raise RpoError(f"{what} {path}: cannot be read ({reason})") from None
    if stat.S_ISDIR(st.st_mode):
        raise RpoError(f"{what} {path} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise RpoError(f"{what} {path} is not a regular file")
    if st.st_size > max_bytes:
        raise RpoError(f"{what} {path} is too large ({st.st_size / 2**20:.1f} MiB; at most {max_bytes / 2**20:g} MiB)")
