"""The one exception type for errors a user can cause.

The CLI prints an :class:`RpoError` as one clear message (no traceback) and exits with
status 2. Code that detects bad input (a malformed task, an unknown plugin name, a missing
mesh or checkpoint) raises it; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class RpoError(Exception):
    """A problem the user can fix: bad task file, unknown plugin, missing file."""

    exit_code = 2

    def __init__(self, message: str, problems: list[str] | None = None):
        self.problems = list(problems or [])
        if self.problems:
            message = message + "\n" + "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(message)


class BackendUnavailable(RpoError):
    """A backend (or its simulator) cannot be used on this machine."""
