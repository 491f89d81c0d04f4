"""Local worker pools of the long commands (``rpo datagen``, ``rpo eval``).

:func:`stop_pool` ends a :class:`~concurrent.futures.ProcessPoolExecutor` at once: the jobs
not yet started are cancelled and the running workers are terminated. The commands call it
when they are interrupted (Ctrl-C, or SIGTERM, which ``rpo`` turns into the same
:class:`KeyboardInterrupt`) or a job fails, so that the command returns within seconds
instead of after the trials or shards in flight, and leaves no worker behind that goes on
writing. ``ProcessPoolExecutor.shutdown(cancel_futures=True)`` alone waits for the running
jobs (Python 3.14 adds ``terminate_workers``; this does what it does).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def stop_pool(ex: ProcessPoolExecutor, join_timeout: float = 5.0) -> None:
    """Cancel the pending jobs of ``ex`` and terminate its worker processes."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=join_timeout)


__all__ = ["stop_pool"]
