"""Progress of long commands, on a terminal and in a log file.

rich's live progress bar draws only on a terminal: under ``nohup ... > log &`` or in a CI
log it shows nothing until the end. :func:`progress` returns rich's
:class:`~rich.progress.Progress` when the console is a terminal and otherwise a
:class:`LineProgress`, which takes the same calls (``add_task``, ``update``, ``reset``,
used as a context manager) and prints one plain line per task at most every ``every_s``
seconds and when the task completes::

    trials: 17/90 (19 %) GAT Joint Mask 5/6/6, Heuristic 4/6/6 · 4:03 elapsed, ~17:50 left

A task added with ``log=False`` (e.g. the batches inside an epoch) is tracked but not
printed.
"""
from __future__ import annotations

import time
from typing import Any


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class LineProgress:
    """rich's ``Progress`` calls, printed as plain lines (see the module's docstring)."""

    def __init__(self, console: Any, every_s: float = 30.0):
        self.console, self.every_s = console, float(every_s)
        self.tasks: dict[int, dict[str, Any]] = {}

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        for tid, t in self.tasks.items():  # the last state of every task not yet printed
            if t["log"] and t["printed"] != (t["completed"], t["fields"].get("info")):
                self._print(tid)

    def add_task(self, description: str, total: float | None = 100.0, completed: float = 0, **fields: Any) -> int:
        tid = len(self.tasks)
        log = bool(fields.pop("log", True))
        self.tasks[tid] = dict(description=description, total=total, completed=completed, fields=fields, log=log,
                               start=time.monotonic(), last=float("-inf"), printed=None)
        return tid

    def update(self, task_id: int, *, total: float | None = None, completed: float | None = None,
               advance: float | None = None, description: str | None = None, **fields: Any) -> None:
        t = self.tasks[task_id]
        if total is not None:
            t["total"] = total
        if completed is not None:
            t["completed"] = completed
        if advance is not None:
            t["completed"] += advance
        if description is not None:
            t["description"] = description
        t["fields"].update(fields)
        done = t["total"] is not None and t["completed"] >= t["total"]
        first_done = done and (t["printed"] is None or t["printed"][0] < t["total"])  # completion prints once
        if t["log"] and (first_done or time.monotonic() - t["last"] >= self.every_s):
            self._print(task_id)

    def reset(self, task_id: int, *, total: float | None = None, description: str | None = None, **fields: Any) -> None:
        t = self.tasks[task_id]
        t.update(completed=0, start=time.monotonic(), printed=None)
        self.update(task_id, total=total, description=description, **fields)

    def _print(self, task_id: int) -> None:
        t = self.tasks[task_id]
        done, total = t["completed"], t["total"]
        elapsed = time.monotonic() - t["start"]
        head = f"{t['description'].strip()}: {done:g}"
        if total:
            head += f"/{total:g} ({100 * done / total:.0f} %)"
        info = str(t["fields"].get("info") or "")
        tail = f"{_clock(elapsed)} elapsed"
        if total and 0 < done < total:
            tail += f", ~{_clock(elapsed / done * (total - done))} left"
        self.console.print(" ".join(p for p in (head, info) if p) + f" · {tail}", markup=False, highlight=False,
                           soft_wrap=True)
        t.update(last=time.monotonic(), printed=(done, t["fields"].get("info")))


def progress(*columns: Any, console: Any = None, every_s: float = 30.0, **kwargs: Any) -> Any:
    """rich's ``Progress(*columns, console=console, **kwargs)`` on a terminal, else a
    :class:`LineProgress` printing to the same console every ``every_s`` seconds."""
    from rich import get_console
    from rich.progress import Progress

    con = console if console is not None else get_console()
    if con.is_terminal:
        return Progress(*columns, console=con, **kwargs)
    return LineProgress(con, every_s=every_s)
