"""The local backend: `workers` worker processes, each a one-process `ProcessPoolExecutor`.

One executor per worker, so that when a worker dies hard (segfault, OOM killer, `os._exit`) exactly one
task is in flight on it: that executor is broken (`BrokenProcessPool`), the task is known, the executor is
replaced, and the task runs once more (`RETRIES`); a second death records it as an error row. One shared
`ProcessPoolExecutor` would instead fail every task in flight with no way to tell which one killed it.
Workers are spawned (a fresh interpreter with the parent's `sys.path` and environment), ignore SIGINT
(the parent decides what Ctrl-C means), and `start` warms them up (imports, compiled kernels) before timing
starts; a replacement for a dead worker skips that.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from .axes import Task
from .worker import error_row, run_task, warm_up

RETRIES = 1  # a task whose worker dies is started again this many times
POLL_S = 0.25  # how often the loop looks at the stop flag while waiting


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@dataclass
class _Worker:
    executor: ProcessPoolExecutor
    warm: Future  # the first call (a warm-up, or just os.getpid for a replacement); its result is the pid

    @property
    def pid(self) -> int | None:
        return self.warm.result() if self.warm.done() and not self.warm.exception() else None


class LocalPool:
    """Runs tasks on `workers` local processes; `run` streams rows to a callback as they finish."""

    name = "local"

    def __init__(self, workers: int, controllers: list[str]) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers
        self.controllers = controllers
        self._context = multiprocessing.get_context("spawn")
        self._slots: list[_Worker | None] = [None] * workers

    def _start(self, i: int, warm: bool = False) -> _Worker:
        executor = ProcessPoolExecutor(1, mp_context=self._context, initializer=_ignore_sigint)
        first = executor.submit(warm_up, self.controllers) if warm else executor.submit(os.getpid)
        self._slots[i] = worker = _Worker(executor, first)
        return worker

    def start(self) -> None:
        """Start and warm up every worker (in parallel); returns when all are ready."""
        for worker in [self._start(i, warm=True) for i in range(self.workers)]:
            worker.warm.result()

    def run(self, tasks: Iterable[Task], on_row: Callable[[dict[str, Any]], None],
            stop: Callable[[], bool] = lambda: False) -> bool:  # fmt: skip
        """Run every task, calling `on_row(row)` in this thread as each finishes. Returns False if `stop()`
        became true first (the tasks in flight are then abandoned and their workers killed)."""
        queue = deque((task, 1) for task in tasks)
        running: dict[Future, tuple[int, Task, int]] = {}
        try:
            while queue or running:
                if stop():
                    return False
                busy = {slot for slot, _, _ in running.values()}
                for i in range(self.workers):
                    if queue and i not in busy:
                        task, attempt = queue.popleft()
                        worker = self._slots[i] or self._start(i)
                        running[worker.executor.submit(run_task, task)] = (i, task, attempt)
                done, _ = wait(running, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for future in done:
                    i, task, attempt = running.pop(future)
                    try:
                        row = future.result()
                    except BrokenProcessPool:
                        self._discard(i)
                        if attempt <= RETRIES:
                            queue.appendleft((task, attempt + 1))
                            continue
                        row = error_row(task, f"worker process died on each of {attempt} attempts", attempt)
                    except Exception as err:  # noqa: BLE001 - e.g. a task that cannot be pickled
                        row = error_row(task, f"{type(err).__name__}: {err}", attempt)
                    row["attempts"] = attempt
                    on_row(row)
            return True
        finally:
            if running:  # stopped: do not wait for runs in flight
                for i, _, _ in running.values():
                    self._discard(i, kill=True)

    def _discard(self, i: int, kill: bool = False) -> None:
        worker, self._slots[i] = self._slots[i], None
        if worker is None:
            return
        if kill and worker.pid is not None:
            try:
                os.kill(worker.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        worker.executor.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Stop every worker."""
        for i in range(self.workers):
            worker = self._slots[i]
            if worker is not None:
                worker.executor.shutdown(wait=True, cancel_futures=True)
                self._slots[i] = None
