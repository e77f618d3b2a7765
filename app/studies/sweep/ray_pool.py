"""The Ray backend: one Ray task per run, `max_retries=1` (Ray restarts a task whose worker process died,
once), results streamed with `ray.wait` from a bounded set in flight.

`RayPool(None, n)` starts a local Ray instance with n CPUs, unless this process is already connected to
one (then it uses that and leaves it running; a caller connected to a remote cluster ships the code itself). `RayPool(address)` joins a running cluster (`auto` on one of its nodes,
`ray://head:10001` from outside; `ray.init` also honours RAY_ADDRESS). The code goes with the tasks as the
task's `runtime_env`: to a cluster, the source checkout as `working_dir` (its `.git`, caches and
recordings excluded), so the nodes need only the dependencies installed; to a local instance, just
PYTHONPATH pointing at the checkout (same files, same compiled-kernel cache, nothing copied). Ray is an
optional extra: `pip install passivity-cbf[ray]`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from .axes import Task
from .worker import CRASH_ENV, error_row, run_task, warm_up

ROOT = Path(__file__).resolve().parents[3]  # the checkout holding app/, controllers/ and assets/
EXCLUDES = [".git", "**/__pycache__", "recordings", "sweeps", "*.rrd", "*.parquet", "*.jsonl", "docs", ".ci"]
POLL_S = 0.25


def _is_checkout(root: Path) -> bool:
    return (root / "pyproject.toml").exists() and (root / "assets").is_dir() and (root / "controllers").is_dir()


def runtime_env(cluster: bool) -> dict[str, Any]:
    """What a task needs to import this code: see the module docstring."""
    env_vars = {"RAY_USAGE_STATS_ENABLED": "0"}
    if os.environ.get(CRASH_ENV):
        env_vars[CRASH_ENV] = os.environ[CRASH_ENV]
    out: dict[str, Any] = {"env_vars": env_vars}
    if _is_checkout(ROOT):
        if cluster:
            out["working_dir"] = str(ROOT)
            out["excludes"] = EXCLUDES
        else:
            env_vars["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    return out


class RayPool:
    """Runs tasks as Ray tasks; same interface as `LocalPool` (start, run, close)."""

    name = "ray"

    def __init__(self, address: str | None, workers: int | None, controllers: list[str]) -> None:
        self.address, self.workers, self.controllers = address, workers, controllers
        self._started = False
        self._remote = None

    def start(self) -> None:
        """Connect (or start a local instance) and warm up one task per CPU."""
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        import ray

        options: dict[str, Any] = {}
        if not ray.is_initialized():
            # A working_dir is uploaded only as the job's runtime_env (ray.init), never a task's.
            cluster = self.address is not None or bool(os.environ.get("RAY_ADDRESS"))
            local = {} if cluster else {"num_cpus": self.workers, "include_dashboard": False}
            ray.init(address=self.address, runtime_env=runtime_env(cluster), log_to_driver=False, **local)
            self._started = True
        else:  # connected by the caller: add what a task of a local instance needs (env_vars are per task)
            options["runtime_env"] = runtime_env(cluster=False)
        self._remote = ray.remote(max_retries=1, retry_exceptions=False, num_cpus=1)(run_task).options(**options)
        warm = ray.remote(num_cpus=1, max_retries=1)(warm_up).options(**options)
        ray.get([warm.remote(self.controllers) for _ in range(self.cpus())])

    def cpus(self) -> int:
        import ray

        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def run(self, tasks: Iterable[Task], on_row: Callable[[dict[str, Any]], None],
            stop: Callable[[], bool] = lambda: False) -> bool:  # fmt: skip
        """Run every task, calling `on_row(row)` as each finishes; False if `stop()` became true first (the
        tasks still pending are then cancelled)."""
        import ray

        todo = list(tasks)[::-1]
        limit = 2 * self.cpus()
        pending: dict[Any, Task] = {}
        try:
            while todo or pending:
                if stop():
                    return False
                while todo and len(pending) < limit:
                    task = todo.pop()
                    pending[self._remote.remote(task)] = task
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    task = pending.pop(ref)
                    try:
                        row = ray.get(ref)
                    except ray.exceptions.WorkerCrashedError as err:
                        row = error_row(task, f"worker process died on each of 2 attempts: {_first_line(err)}", 2)
                    except ray.exceptions.RayError as err:
                        row = error_row(task, f"{type(err).__name__}: {_first_line(err)}", None)
                    on_row(row)
            return True
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
