"""Helpers shared by the web-app tests: free ports, polling, and an `App` on free ports."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from app.web.server import App, ServeOptions


def free_port() -> int:
    """A TCP port nobody listens on right now (the OS picks it)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(predicate: Callable[[], object], timeout: float = 10.0,
               what: str | Callable[[], str] = "condition") -> object:
    """Poll `predicate` until it is truthy; AssertionError naming `what` (or what it returns then) after
    `timeout` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what() if callable(what) else what}")


def start_app(recordings: Path, *, rerun: bool = False, **options) -> App:
    """A started `App` on free ports (stop it yourself)."""
    app = App(ServeOptions(port=free_port(), rerun_grpc_port=free_port(), rerun_web_port=free_port(),
                           no_rerun=not rerun, recordings_dir=recordings, **options))  # fmt: skip
    app.start()
    return app


def rss_mb() -> float:
    """This process's resident set size, MB (Linux: /proc/self/status)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def rrd_contents(path: Path) -> tuple[dict[str, int], list[str]]:
    """Rows per entity path (temporal data) and the event texts of an `.rrd` file, read back with Rerun."""
    import rerun.chunk

    rows: dict[str, int] = {}
    events: list[str] = []
    for chunk in rerun.chunk.RrdReader(str(path)).stream():
        if chunk.is_static:
            continue
        entity = str(chunk.entity_path)
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
        if entity == "/events/log":
            batch = chunk.to_record_batch()
            column = next(name for name in batch.schema.names if name.endswith(":text"))
            events += [str(v) for values in batch.column(column).to_pylist() for v in (values or [])]
    return rows, events


def rrd_times(path: Path, entity: str, timeline: str = "sim_time", truncated_ok: bool = False) -> np.ndarray:
    """The `timeline` values (s) of every row of `entity` in an `.rrd` file, in file order. `truncated_ok`: the
    file's writer may have been killed mid-frame; read what precedes the cut. (Rerun's reader rejects such a file
    whole, so its complete messages are first copied out by `rerun rrd filter --continue-on-error`.)"""
    try:
        return _rrd_times(path, entity, timeline)
    except RuntimeError:
        if not truncated_ok:
            raise
    salvaged = path.with_name(f"{path.stem}-salvaged.rrd")
    subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", "filter", "--continue-on-error", "-o", str(salvaged),
                    str(path)], check=True, capture_output=True)  # fmt: skip
    return _rrd_times(salvaged, entity, timeline)


def _rrd_times(path: Path, entity: str, timeline: str) -> np.ndarray:
    import rerun.chunk

    times = [chunk.to_record_batch().column(timeline).cast("int64").to_numpy() * 1e-9  # duration, ns
             for chunk in rerun.chunk.RrdReader(str(path)).stream()
             if str(chunk.entity_path) == entity and not chunk.is_static]  # fmt: skip
    return np.concatenate(times) if times else np.empty(0)
