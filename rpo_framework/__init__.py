"""rpo: long-horizon manipulation planning for rigid point-cloud objects."""

from __future__ import annotations

from importlib import metadata as _md

from .errors import RpoError
from .hookspecs import hookimpl

try:
    __version__ = _md.version("rpo")
except _md.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"

__all__ = ["RpoError", "hookimpl", "__version__"]
