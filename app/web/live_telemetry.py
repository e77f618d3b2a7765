"""The web app's Rerun side: the `rerun --serve-web` subprocess, the live stream and the telemetry thread.

The live stream goes to a `rerun --serve-web` subprocess (`RerunServer`, bound to one host; the SDK's
in-process servers bind 0.0.0.0 and cannot be stopped); a recording made while streaming is a second
`RecordingStream` with a file sink (`LiveTelemetry`), so the live stream never changes sinks and a
recording's cost in memory does not grow with its length. What is logged, and where, is `app.telemetry`'s.
"""

from __future__ import annotations

import ctypes
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable
from urllib.parse import quote

import rerun as rr
import rerun_cli

from controllers import CONTROLLER_NAMES

from ..telemetry import (APP_ID, TickBuffer, blueprint, compare_blueprint, compare_prefix, file_recording, log_event,
                         log_styles)
from ..usage import DEFAULT_LIVE_EVERY
from .handover import BoundedQueue
from .live_loop import Event

COMPARE_LIVE_BLOCKS = 2.5  # compare mode's live blocks, in single-arm blocks (`LiveTelemetry`)


def live_recording(url: str) -> rr.RecordingStream:
    """A recording stream that streams to a gRPC proxy at `url` (`rerun+http://HOST:PORT/proxy`)."""
    rec = rr.RecordingStream(APP_ID)
    rec.connect_grpc(url, default_blueprint=blueprint())
    log_styles(rec)
    return rec


def _connect_host(host: str) -> str:
    """The address a local client uses to reach a server bound to `host`."""
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host


def port_in_use(host: str, port: int) -> bool:
    """Whether something accepts TCP connections on (host, port)."""
    with socket.socket() as sock:
        sock.settimeout(0.2)
        return sock.connect_ex((_connect_host(host), port)) == 0


class RerunServer:
    """A `rerun --serve-web` subprocess: the gRPC proxy the SDK streams to and the bundled web viewer,
    both bound to `host`. `start` waits until both ports accept connections.

    The proxy keeps `memory_limit` of history (dropping the oldest beyond it) and sends a viewer that
    connects late the newest data first (`--newest-first`), so the viewer shows the live edge at once
    instead of replaying minutes of history oldest-first."""

    def __init__(self, host: str, grpc_port: int, web_port: int, memory_limit: str) -> None:
        self.host, self.grpc_port, self.web_port = host, grpc_port, web_port
        self.memory_limit = memory_limit
        self._proc: subprocess.Popen | None = None
        self._log = tempfile.TemporaryFile()  # not a pipe: a full pipe would block the viewer

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{_connect_host(self.host)}:{self.grpc_port}/proxy"

    def viewer_url(self) -> str:
        """The web viewer opened directly on the live stream (WebGL: software WebGPU crashes the viewer)."""
        return f"http://{_connect_host(self.host)}:{self.web_port}/?url={quote(self.grpc_url, safe='')}&renderer=webgl"

    def start(self, timeout: float = 15.0) -> None:
        """Start the subprocess; RuntimeError naming the port if one is taken or it does not come up."""
        ports = (self.grpc_port, self.web_port)
        for port in ports:
            if port_in_use(self.host, port):
                raise RuntimeError(f"rerun: port {port} on {self.host} is already in use")
        binary = Path(rerun_cli.__file__).with_name("rerun")
        cmd = [str(binary), "--serve-web", "--bind", self.host, "--port", str(self.grpc_port),
               "--web-viewer-port", str(self.web_port), "--server-memory-limit", self.memory_limit, "--newest-first"]  # fmt: skip
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                      start_new_session=True, preexec_fn=_die_with_parent())  # fmt: skip
        deadline = time.monotonic() + timeout
        while not all(port_in_use(self.host, p) for p in ports):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"rerun --serve-web did not start: {self._log_tail()}")
            time.sleep(0.05)

    def stop(self, timeout: float = 1.0) -> None:
        """Terminate the subprocess (SIGTERM, then SIGKILL after `timeout` s)."""
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def _log_tail(self) -> str:
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else "no output"


def _die_with_parent() -> Callable[[], None] | None:
    """For `Popen(preexec_fn=…)`: the child asks Linux to SIGTERM it when the thread that started it dies, even
    by SIGKILL, so a killed server leaves no `rerun` holding its ports; None where there is no prctl. `prctl`
    is looked up here, in the parent: between fork and exec the child only calls it."""
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    PR_SET_PDEATHSIG = 1
    return lambda: prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


def recording_path(directory: Path) -> Path:
    """A fresh timestamped `.rrd` path under `directory` (millisecond resolution)."""
    now = time.time()
    return directory / f"passivity-cbf-{time.strftime('%Y%m%d-%H%M%S', time.localtime(now))}-{int(1000 * now) % 1000:03d}.rrd"


@dataclass(frozen=True, slots=True)
class _Recording:
    stream: rr.RecordingStream
    path: Path
    started: float  # the app's clock when it started, s


class LiveTelemetry:
    """The telemetry thread: drains the control loop's samples and events into the live stream
    (decimated by `live_every`) and, while one is open, a full-rate recording written to disk as it goes.

    The control thread only appends to `source`; all rerun calls happen here or under `_lock` in
    `start_recording` / `stop_recording` (which any thread may call).
    """

    def __init__(self, source: BoundedQueue, live: rr.RecordingStream | None, *, live_every: int = DEFAULT_LIVE_EVERY,
                 block: int = 100, period_s: float = 0.05) -> None:  # fmt: skip
        self.source = source
        self.live = live
        self.period_s = period_s
        self._live_block, self._live_every = max(1, block // live_every), live_every  # 0.1 s a block at 1 kHz
        # Compare mode's arms send blocks of COMPARE_LIVE_BLOCKS times that (0.25 s at 1 kHz): a block costs the
        # thread ~0.2 ms whatever its length (14 entities, one Arrow batch each), and at 0.1 s the four arms'
        # blocks cost 21 µs per arm and tick, a tenth of what the control thread has for them at 1 kHz.
        self._compare_live_block = max(1, round(COMPARE_LIVE_BLOCKS * self._live_block))
        self._rec_block = 10 * block  # 1 s a chunk: a file's index grows with its chunks
        # One buffer per arm label (None outside compare mode; a controller's name inside it).
        self._live_buffers: dict[str | None, TickBuffer] = {}
        self._rec_buffers: dict[str | None, TickBuffer] = {}
        self._compare = False  # the layout the streams show: compare mode's or the single arm's
        self._recording: _Recording | None = None
        self._clock = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)

    @property
    def recording(self) -> bool:
        return self._recording is not None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Drain what is left, flush the live stream and stop the thread."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        with self._lock:
            self._drain()
            if self.live is not None:
                for buffer in self._live_buffers.values():
                    buffer.flush([self.live])
                try:
                    self.live.flush(timeout_sec=1.0)
                except RuntimeError as err:  # the Rerun proxy went away: nothing to deliver to, stop anyway
                    print(f"passivity-cbf: live stream: {err}", file=sys.stderr, flush=True)

    def start_recording(self, directory: Path) -> Path | None:
        """Begin a fresh recording at the current time, streamed to a new `.rrd` under `directory`;
        None if one is already open."""
        with self._lock:
            if self._recording is not None:
                return None
            self._drain()
            directory.mkdir(parents=True, exist_ok=True)
            path = recording_path(directory)
            self._recording = _Recording(file_recording(path, CONTROLLER_NAMES if self._compare else None), path,
                                         self._clock)  # fmt: skip
            self._rec_buffers = {}
            log_event([self._recording.stream], self._clock, "recording started")
            return path

    def stop_recording(self) -> Path | None:
        """Finish the open recording (its file is complete when this returns) and return its path; None if
        none is open."""
        with self._lock:
            if self._recording is None:
                return None
            self._drain()
            recording, self._recording = self._recording, None
            rec = recording.stream
            for buffer in self._rec_buffers.values():
                buffer.flush([rec])
            log_event([rec], self._clock, f"recording stopped after {self._clock - recording.started:.3f} s")
            rec.flush(timeout_sec=5.0)
            rec.disconnect()  # closes the file sink
        return recording.path

    def _run(self) -> None:
        failed = ""
        while not self._stop.wait(self.period_s):
            try:
                with self._lock:
                    self._drain()
            except Exception as err:  # a logging failure must not stop telemetry for good: report once, go on
                if repr(err) != failed:
                    failed = repr(err)
                    print(f"passivity-cbf: telemetry: {err!r}", file=sys.stderr, flush=True)

    def _drain(self) -> None:
        live = [self.live] if self.live is not None else []
        rec = [self._recording.stream] if self._recording is not None else []
        for item in self.source.take_all():
            self._clock = item.t
            if isinstance(item, Event):
                log_event(live + rec, item.t, item.text, item.level)
                continue
            if (item.arm is not None) != self._compare:
                self._switch_layout(live, rec)
            if live:
                block = self._live_block if item.arm is None else self._compare_live_block
                buffer = _buffer(self._live_buffers, item.arm, block, self._live_every)
                if buffer.add(item.tick, item.epsilon, t=item.t):
                    buffer.flush(live)
            if rec:
                buffer = _buffer(self._rec_buffers, item.arm, self._rec_block)
                if buffer.add(item.tick, item.epsilon, t=item.t):
                    buffer.flush(rec)

    def _switch_layout(self, live: list[rr.RecordingStream], rec: list[rr.RecordingStream]) -> None:
        """Compare mode began or ended: send what the old arms buffered, then the other blueprint and styles."""
        for buffers, streams in ((self._live_buffers, live), (self._rec_buffers, rec)):
            for buffer in buffers.values():
                buffer.flush(streams)
            buffers.clear()
        self._compare = not self._compare
        for stream in live + rec:
            stream.send_blueprint(compare_blueprint(CONTROLLER_NAMES) if self._compare else blueprint())
            for controller in CONTROLLER_NAMES if self._compare else (None,):
                log_styles(stream, controller)


def _buffer(buffers: dict[str | None, TickBuffer], arm: str | None, block: int, every: int = 1) -> TickBuffer:
    """The buffer of arm `arm` in `buffers`, made on first use (compare mode's under `compare/<arm>/`)."""
    buffer = buffers.get(arm)
    if buffer is None:
        buffer = buffers[arm] = TickBuffer(block=block, every=every, prefix="" if arm is None else compare_prefix(arm))
    return buffer
