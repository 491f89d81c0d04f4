"""pybullet the library, for both backends: imported without its build banner, and its VHACD
convex decomposition (the pybullet backend's ``collision: decomposed``, the SAPIEN backend's
fallback where CoACD is not installed). No backend is imported here: the SAPIEN backend
uses VHACD through this module, never through the pybullet backend.
"""

from __future__ import annotations

import functools
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


def import_pybullet() -> Any:
    """Import pybullet without its build banner (printed from C onto stderr at import);
    ``None`` when it is not installed."""
    import os
    import sys

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    except ImportError:  # pragma: no cover - pybullet is a hard dependency of rpo
        return None
    finally:
        _flush_c_stdio()
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


def _flush_c_stdio() -> None:
    """Flush the C library's stdio buffers, so that what they hold goes where the file
    descriptors point now."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to flush
        pass


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level output on stdout (pybullet's VHACD prints its whole log there)."""
    import os
    import sys

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # captured or replaced stdout: nothing to do
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@functools.lru_cache(maxsize=1)
def _pybullet() -> Any:
    return import_pybullet()


def vhacd(src: Path, out: Path, log: Path) -> None:
    """Decompose the mesh file ``src`` into convex parts, written to ``out`` as one .obj
    (its log to ``log``), with the settings both backends use. Raises what pybullet raises
    when the decomposition fails."""
    pb = _pybullet()
    with quiet_stdout():
        pb.vhacd(str(src), str(out), str(log), resolution=100000, maxNumVerticesPerCH=64)


def decompose(src: Path, out: Path, log: Path, what: str) -> Path | None:
    """:func:`vhacd` of ``src`` into ``out``, or ``None`` with a warning naming ``what``
    (the mesh) when the decomposition fails or writes no vertices: the caller then uses
    the mesh's convex hull."""
    import warnings

    try:
        vhacd(src, out, log)
    except Exception as exc:  # pybullet raises its own error type for VHACD failures
        warnings.warn(f"convex decomposition of {what} failed ({exc}); using its convex hull")
        return None
    # an unreadable mesh gives a file with an object name and no vertices
    if not out.is_file() or not any(line.startswith("v ") for line in out.read_text(errors="replace").splitlines()):
        warnings.warn(f"convex decomposition of {what} produced nothing; using its convex hull")
        return None
    return out
