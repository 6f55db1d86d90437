"""Worker processes for the service's CPU work: plans, and the heavy responses (cost maps, plots, exports).

Why processes, not threads: seconds of numpy, matplotlib or row-by-row Python in the service's own
process would hold the interpreter lock the control loop needs (measured in issue 13: a cost map built
on the event loop tripped the setpoint watchdog of a running mission). A :class:`WorkerPool` is one or
more spawned processes (never forked: the service has threads and MAVSDK's), started on first use, kept
warm, and run at a lower CPU priority (``nice`` +10), so that on a busy machine the control loop gets the
CPU before a plot does. What goes in and out of a worker is small (file paths, a light plan, JSON); big
arrays travel through files (:mod:`gcs.plans`), never through the pipe, whose unpickling would hold the
lock in the service's process again.

A worker that dies (killed, out of memory) is replaced on the next call; the call that saw it die gets
:class:`~gcs.errors.Unavailable` with a sentence that says to try again. A worker whose service dies
(SIGKILL, a crash) exits within :data:`ORPHAN_CHECK_S`: it holds both ends of the pool's pipes itself, so
it would never see them close, and it stayed behind (72 MB each) after every killed ``herd serve``.
"""
from __future__ import annotations

import asyncio
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, TypeVar

from gcs.errors import Unavailable

T = TypeVar("T")
WORKER_NICE = 10  # added to the service's own niceness in every worker
ORPHAN_CHECK_S = 0.5  # how often a worker looks whether its service is still there


def _start_worker(increment: int, service_pid: int) -> None:
    """Worker initializer: run behind the service's control loop for the CPU, and end with the service."""
    try:
        os.nice(increment)
    except OSError:  # a platform or container without it: the worker still works, at normal priority
        pass
    threading.Thread(target=_exit_when_orphaned, args=(service_pid,), name="orphan-check", daemon=True).start()


def _exit_when_orphaned(service_pid: int) -> None:
    """The service is gone once this process has another parent (it is re-parented when the service dies)."""
    while os.getppid() == service_pid:
        time.sleep(ORPHAN_CHECK_S)
    os._exit(0)  # nothing of the service's is left to finish: not even its pool's queues


class WorkerPool:
    """``await pool.run(fn, *args)``: ``fn(*args)`` in a worker process (``fn`` and the arguments picklable)."""

    def __init__(self, name: str, *, workers: int = 1, nice: int = WORKER_NICE) -> None:
        self.name = name
        self.workers = workers
        self.nice = nice
        self._pool: ProcessPoolExecutor | None = None

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_start_worker, initargs=(self.nice, os.getpid()))
        try:
            return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)
        except BrokenProcessPool:  # the worker died: a new one next time, say so now
            self._pool = None
            raise Unavailable(f"{self.name}_unavailable", f"the {self.name} process died; try again") from None

    def pids(self) -> list[int]:
        """The worker processes' ids (none before the first call): for measurements of their memory."""
        processes = getattr(self._pool, "_processes", None) or {}
        return sorted(processes)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
