"""The single entry point for Open3D.

Open3D's Linux wheels link against ``libusb-1.0.so.0``, which minimal systems lack. The PyPI
package ``libusb-package`` ships that library; loading it globally before ``import open3d``
lets the import succeed. Everything in the project imports Open3D through
:func:`import_open3d`.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path


@functools.cache
def import_open3d():
    """Import Open3D once (preloading libusb if needed), set verbosity to Error, return it."""
    try:
        import libusb_package

        path = libusb_package.get_library_path()
        if path is not None and Path(path).exists():
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    except ImportError:  # open3d may still import if the system provides libusb
        pass
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d
