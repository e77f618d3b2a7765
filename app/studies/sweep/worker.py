"""One sweep task to one row, in whatever process runs it (a local pool worker or a Ray worker).

A row is the run summary flattened (nested dicts become `outer.inner` columns, lists stay lists) plus
`key` (the spec's hash), `status` ("ok" or "error"), `error` (the message), `attempts` (how many times a
worker started it, when known), `axis.*` (the sweep axis values), `spec.*` (the RunSpec's fields) and
`worker.*` (host, pid, the directory its code came from, wall time). Extra summary fields from newer code simply become more columns.

Test hook: a worker exits at once with `os._exit(70)` instead of running a task whose key is listed in the
environment variable `PASSIVITY_CBF_SWEEP_CRASH_KEYS` (comma-separated), to exercise crash handling the way
a segfault or the OOM killer would.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Any

from .axes import Task

CRASH_ENV = "PASSIVITY_CBF_SWEEP_CRASH_KEYS"
CODE = str(Path(__file__).resolve().parents[3])  # the directory this worker imported app/ from


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}} → {"a.b": 1}; lists and scalars as they are."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def spec_of(row: dict[str, Any]):
    """The RunSpec a row was made from."""
    from ..runspec import RunSpec

    return RunSpec.from_dict({k[5:]: v for k, v in row.items() if k.startswith("spec.")})


def base_row(task: Task, status: str, error: str | None, attempts: int | None) -> dict[str, Any]:
    return {"key": task.key, "status": status, "error": error, "attempts": attempts,
            **flatten(task.axes, "axis."), **flatten(task.spec.to_dict(), "spec.")}  # fmt: skip


def error_row(task: Task, message: str, attempts: int | None) -> dict[str, Any]:
    """The row of a task that raised or whose worker died."""
    return base_row(task, "error", message, attempts)


def warm_up(controllers: list[str]) -> int:
    """Import the simulation and load every controller's compiled kernels (a 2-tick run each), so that the
    first timed run of a fresh worker costs what the others do; returns the worker's pid."""
    from ..runspec import RunSpec, execute

    for name in controllers:
        execute(RunSpec(controller=name, scenario="reachable", duration=0.002))
    return os.getpid()


def run_task(task: Task) -> dict[str, Any]:
    """Run one task and return its row; an exception in the run becomes an error row (not retried)."""
    from ..runspec import execute

    if task.key in os.environ.get(CRASH_ENV, "").split(","):
        os._exit(70)
    start = time.perf_counter()
    try:
        summary = execute(task.spec)
    except Exception as err:  # noqa: BLE001 - a row, not a dead sweep
        row = error_row(task, f"{type(err).__name__}: {err}", None)
    else:
        row = flatten(summary) | base_row(task, "ok", None, None)  # the sweep's own fields win a name clash
    row["worker.host"], row["worker.pid"], row["worker.code"] = socket.gethostname(), os.getpid(), CODE
    row["worker.wall_s"] = time.perf_counter() - start
    return row
