"""What the backends' viewers (``backend_settings.gui``, ``rpo run --gui``) share: checks
that a window can open here, made before anything is built, and real-time pacing.

A viewer on a machine without a screen must fail at once with one clear message
(:class:`~rpo_framework.errors.BackendUnavailable`, exit status 2 from the CLI), never
hang or end the process: pybullet's GUI, started without an X server it can reach, prints
"cannot connect to X server" and exits the whole process, so :func:`x11_problem` asks
Xlib first, exactly as pybullet would.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import time
from typing import Callable

#: Where the user learns what else to do (appended to every "no window here" message).
HINT = "run without --gui (the run's pictures are written to its output folder), or where a screen is attached"


def _x11_platform() -> bool:
    """Whether windows here are X11 or Wayland ones, found through DISPLAY / WAYLAND_DISPLAY."""
    return not sys.platform.startswith(("win", "darwin", "cygwin"))


def display_problem() -> str | None:
    """Why no window can open here, or ``None``: on Linux and the BSDs, neither
    ``DISPLAY`` nor ``WAYLAND_DISPLAY`` is set (Windows and macOS always have a desktop;
    there the viewer's own start reports a failure)."""
    if _x11_platform() and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display: neither DISPLAY nor WAYLAND_DISPLAY is set"
    return None


def x11_problem() -> str | None:
    """Why an X11 window (pybullet's GUI) cannot open here, or ``None``: no ``DISPLAY``,
    no Xlib, or Xlib cannot connect to the X server ``DISPLAY`` names."""
    if not _x11_platform():
        return None
    problem = display_problem()
    if problem:
        return problem
    display = os.environ.get("DISPLAY")
    if not display:
        return "no X display: DISPLAY is not set (pybullet's window is an X11 one; under Wayland it needs XWayland)"
    try:
        xlib = ctypes.CDLL(ctypes.util.find_library("X11") or "libX11.so.6")
    except OSError:
        return "the X11 library (libX11) cannot be loaded"
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = xlib.XOpenDisplay(None)
    if not handle:
        return f"cannot connect to the X server of DISPLAY={display}"
    xlib.XCloseDisplay(handle)
    return None


class RealTimePacer:
    """Holds simulated time to the wall clock while a viewer is open: :meth:`tick` after
    every physics step of ``time_step`` seconds sleeps until the wall clock has caught up
    (a step that took longer is not made up for) and calls ``redraw`` at most ``fps``
    times a second (a viewer that draws only when asked, such as SAPIEN's)."""

    def __init__(self, time_step: float, redraw: Callable[[], None] | None = None, fps: float = 60.0):
        self.time_step, self.redraw, self.frame_s = float(time_step), redraw, 1.0 / fps
        self._due = time.perf_counter()
        self._frame_due = self._due

    def tick(self) -> None:
        now = time.perf_counter()
        self._due = max(self._due + self.time_step, now)  # a slow step is not made up for
        if self.redraw is not None and now >= self._frame_due:
            self.redraw()
            self._frame_due = now + self.frame_s
        wait = self._due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
