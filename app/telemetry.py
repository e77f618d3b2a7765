"""Rerun: the blueprint, batched scalar logging of ticks, `.rrd` recordings and the live stream.

Every rerun call of the project lives here (the API moves between releases). Scalars are buffered and
sent with `send_columns` in blocks, which costs a few µs per tick instead of ~40 µs per `rr.log` call.
The web app's live stream goes to a `rerun --serve-web` subprocess (`RerunServer`, bound to one host;
the SDK's in-process servers bind 0.0.0.0 and cannot be stopped); a recording made while streaming is a
second `RecordingStream` with a file sink (`LiveTelemetry`), so the live stream never changes sinks and a
recording's cost in memory does not grow with its length.
Entity paths are a contract shared by `run --record` and the web app: `plots/V`, `plots/Vdot`, `plots/mu`,
`plots/epsilon`, `plots/supplied_energy` and `plots/passivity_margin` (the passivity ledger's S and L),
`plots/external_force` (the observer's estimate of the force at the tool, 3, N) and `plots/external_torque`
(its external joint torque, 7, N·m); also `plots/tau` (7 joints), `timing/step_us`, `timing/solve_us`, `pose/tool`,
`pose/reference`, `pose/goal` (positions, m) and `events/log` (controller switches, resets, notices).
Compare mode (`run --compare`, `paper`, and the web app's compare mode, live and recorded) logs each
controller's entities under `compare/<controller>/` (its `plots/*` as above) with `compare_blueprint`, which
overlays the four μ, V and V̇ traces in the controllers' colours (`palette.py`).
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

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli

from controllers import CONTROLLER_NAMES

from .handover import BoundedQueue
from .live_loop import Event
from .palette import CONTROLLER_COLORS, EPSILON_COLOR
from .session import Tick
from .usage import DEFAULT_LIVE_EVERY

APP_ID = "passivity_cbf"
TIMELINE = "sim_time"
SCALARS = {  # entity path -> per-tick width
    "plots/V": 1, "plots/Vdot": 1, "plots/mu": 1, "plots/epsilon": 1, "plots/tau": 7,
    "plots/supplied_energy": 1, "plots/passivity_margin": 1, "plots/external_force": 3, "plots/external_torque": 7,
    "timing/step_us": 1, "timing/solve_us": 1, "pose/tool": 3, "pose/reference": 3, "pose/goal": 3,
}  # fmt: skip


_NO_TORQUE = np.zeros(7)
LIVE_WINDOW_S = 10.0  # the time-series views show the last seconds before the time cursor


def _series(name: str, origin: str, contents: str | list[str] | None = None) -> rrb.TimeSeriesView:
    """A time-series view over the last `LIVE_WINDOW_S` before the cursor (which follows the live edge)."""
    window = rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S), rrb.TimeRangeBoundary.cursor_relative()
    return rrb.TimeSeriesView(
        name=name, origin=origin, contents=contents if contents is not None else "$origin/**",
        time_ranges=rrb.VisibleTimeRange(TIMELINE, start=window[0], end=window[1]),
        axis_x=rrb.TimeAxis(view_range=rrb.TimeRange(start=window[0], end=window[1])),
    )


def blueprint() -> rrb.Blueprint:
    """Three time-series views (V, V̇, μ against ε) over tabs with τ and the step time, each showing the last
    10 s; the time panel follows the live edge (collapsed)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                _series("Storage V (J)", "/plots", "/plots/V"),
                _series("V̇ (W)", "/plots", "/plots/Vdot"),
                _series("Manipulability μ and ε", "/plots", ["/plots/mu", "/plots/epsilon"]),
            ),
            rrb.Vertical(
                rrb.Tabs(
                    _series("Passivity ledger (J)", "/plots", ["/plots/supplied_energy", "/plots/passivity_margin"]),
                    _series("Torque τ (N·m)", "/plots", "/plots/tau"),
                    _series("External force, estimated (N)", "/plots", "/plots/external_force"),
                    _series("External joint torque, estimated (N·m)", "/plots", "/plots/external_torque"),
                    _series("Step time (µs)", "/timing"),
                    _series("Positions (m)", "/pose"),
                ),
                rrb.TextLogView(name="Events", origin="/events"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def compare_prefix(controller: str) -> str:
    """Where one controller's entities live in compare mode: `compare/<controller>/`."""
    return f"compare/{controller}/"


def compare_blueprint(controllers: list[str] | tuple[str, ...]) -> rrb.Blueprint:
    """The compare view: μ (with each run's ε), V and V̇ of every controller overlaid, one colour a controller,
    beside a tab per controller with its torques and ledger."""

    def overlay(name: str, leaf: str, extra: tuple[str, ...] = ()) -> rrb.TimeSeriesView:
        paths = [f"/{compare_prefix(c)}plots/{leaf}" for c in controllers]
        return _series(name, "/compare", paths + [f"/{compare_prefix(c)}plots/{e}" for c in controllers for e in extra])

    per_controller = [_series(f"{c}: τ (N·m)", f"/{compare_prefix(c)}plots", f"/{compare_prefix(c)}plots/tau")
                      for c in controllers]  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                overlay("Manipulability μ and ε", "mu", ("epsilon",)),
                overlay("Storage V (J)", "V"),
                overlay("V̇ (W)", "Vdot"),
            ),
            rrb.Vertical(rrb.Tabs(*per_controller), rrb.TextLogView(name="Events", origin="/events")),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def file_recording(path: str | Path, compare: list[str] | tuple[str, ...] | None = None) -> rr.RecordingStream:
    """A recording stream that writes to `path` (an `.rrd`), with the blueprint (the compare blueprint of these
    controllers if `compare`)."""
    rec = rr.RecordingStream(APP_ID)
    rec.save(str(path), default_blueprint=blueprint() if compare is None else compare_blueprint(compare))
    if compare is None:
        _log_styles(rec)
    for controller in compare or ():
        _log_styles(rec, controller)
    return rec


def _log_styles(rec: rr.RecordingStream, controller: str | None = None) -> None:
    """Series names and colours: the single-arm ones, or (compare mode) one colour for this controller's traces."""
    if controller is None:
        prefix = ""
        styles = {"plots/V": ("V", [66, 135, 245]), "plots/Vdot": ("V̇", [230, 120, 30]),
                  "plots/mu": ("μ", [40, 170, 90]), "plots/epsilon": ("ε", [220, 40, 40])}  # fmt: skip
    else:
        prefix, color = compare_prefix(controller), list(CONTROLLER_COLORS[controller])
        styles = {"plots/V": (f"V {controller}", color), "plots/Vdot": (f"V̇ {controller}", color),
                  "plots/mu": (f"μ {controller}", color), "plots/epsilon": (f"ε {controller}", list(EPSILON_COLOR))}  # fmt: skip
    styles |= {"plots/supplied_energy": ("S supplied", [230, 138, 30]),
               "plots/passivity_margin": ("L = V − V₀ − S", [142, 68, 173])}  # fmt: skip
    for path, (name, color) in styles.items():
        rec.log(prefix + path, rr.SeriesLines(names=name, colors=color), static=True)
    rec.log(prefix + "plots/tau", rr.SeriesLines(names=[f"τ{i + 1}" for i in range(7)]), static=True)
    rec.log(prefix + "plots/external_force", rr.SeriesLines(names=["F̂x", "F̂y", "F̂z"]), static=True)
    rec.log(prefix + "plots/external_torque", rr.SeriesLines(names=[f"τ̂{i + 1}" for i in range(7)]), static=True)


def log_event(recs: list[rr.RecordingStream], t: float, text: str, level: str = "INFO") -> None:
    """A text event (controller switch, reset, notice) at simulated time t."""
    for rec in recs:
        rec.set_time(TIMELINE, duration=t)
        rec.log("events/log", rr.TextLog(text, level=level))


class TickBuffer:
    """Collects ticks and sends them to one or more recordings as columns, `block` ticks at a time.

    `every` decimates (1 = every tick); `prefix` goes before every entity path (compare mode's
    `compare/<controller>/`). Not thread-safe: one thread adds and flushes.
    """

    def __init__(self, block: int = 100, every: int = 1, prefix: str = "") -> None:
        self.block = block
        self.every = every
        self.prefix = prefix
        self._count = 0
        self._t: list[float] = []
        self._rows: dict[str, list] = {path: [] for path in SCALARS}

    def __len__(self) -> int:
        return len(self._t)

    def add(self, tick: Tick, epsilon: float, t: float | None = None) -> bool:
        """Buffer one tick (or skip it when decimating); True when a block is full.

        `t` overrides the tick's simulated time on the timeline (the web app's clock runs on across resets).
        """
        self._count += 1
        if (self._count - 1) % self.every:
            return False
        c, rows = tick.command, self._rows
        self._t.append(tick.t if t is None else t)
        rows["plots/V"].append(c.V)
        rows["plots/Vdot"].append(c.Vdot)
        rows["plots/mu"].append(c.mu)
        rows["plots/epsilon"].append(epsilon)
        rows["plots/tau"].append(c.tau)
        rows["plots/external_force"].append(tick.external_force_estimate)
        rows["plots/external_torque"].append(tick.tau_ext_estimate if tick.tau_ext_estimate is not None else _NO_TORQUE)
        rows["plots/supplied_energy"].append(tick.supplied_energy)
        rows["plots/passivity_margin"].append(tick.passivity_margin)
        rows["timing/step_us"].append(tick.step_time_s * 1e6)
        rows["timing/solve_us"].append(c.solve_time_s * 1e6)
        rows["pose/tool"].append(tick.tool_p)
        rows["pose/reference"].append(tick.reference.p)
        rows["pose/goal"].append(tick.goal.p)
        return len(self._t) >= self.block

    def flush(self, recs: list[rr.RecordingStream]) -> None:
        """Send what is buffered to every recording and clear the buffer."""
        if not self._t:
            return
        times = rr.TimeColumn(TIMELINE, duration=np.asarray(self._t))
        for path, width in SCALARS.items():
            values = np.asarray(self._rows[path], dtype=float)
            values = np.where(np.isfinite(values), values, np.nan)
            if width > 1:
                values = values.reshape(len(self._t), width)
            columns = rr.Scalars.columns(scalars=values)
            for rec in recs:
                rr.send_columns(self.prefix + path, indexes=[times], columns=columns, recording=rec)
        self._t.clear()
        for rows in self._rows.values():
            rows.clear()



def live_recording(url: str) -> rr.RecordingStream:
    """A recording stream that streams to a gRPC proxy at `url` (`rerun+http://HOST:PORT/proxy`)."""
    rec = rr.RecordingStream(APP_ID)
    rec.connect_grpc(url, default_blueprint=blueprint())
    _log_styles(rec)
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
                buffer = _buffer(self._live_buffers, item.arm, self._live_block, self._live_every)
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
                _log_styles(stream, controller)


def _buffer(buffers: dict[str | None, TickBuffer], arm: str | None, block: int, every: int = 1) -> TickBuffer:
    """The buffer of arm `arm` in `buffers`, made on first use (compare mode's under `compare/<arm>/`)."""
    buffer = buffers.get(arm)
    if buffer is None:
        buffer = buffers[arm] = TickBuffer(block=block, every=every, prefix="" if arm is None else compare_prefix(arm))
    return buffer


# -- the sweep's goal map (DIR/sweep.rrd) ---------------------------------------------------------------

OUTCOME_COLORS = {"held": [40, 170, 90], "violated": [240, 170, 30], "diverged": [220, 40, 40],
                  "error": [140, 140, 140]}  # fmt: skip
BASE_HALF_SIZE = [0.05, 0.05, 0.08]  # m: a box standing for the arm's base link


def goal_map_blueprint(controllers: list[str]) -> rrb.Blueprint:
    """One 3-D view per controller, each showing its goals and the arm's base, over the colour legend."""
    eye = rrb.EyeControls3D(position=[2.6, -2.6, 2.0], look_target=[0.0, 0.0, 0.4], eye_up=[0.0, 0.0, 1.0])
    views = [rrb.Spatial3DView(name=name, origin="/", contents=[f"/goals/{name}", "/base"], eye_controls=eye)
             for name in controllers]  # fmt: skip
    legend = rrb.TextDocumentView(name="Legend", origin="/legend")
    return rrb.Blueprint(rrb.Vertical(rrb.Grid(*views), legend, row_shares=[12, 1]), collapse_panels=True)


def write_goal_map(path: str | Path, points: dict[str, list[tuple[tuple[float, float, float], str, str]]]) -> None:
    """`path` (an .rrd): each controller's goals as 3-D points (entity `goals/NAME`) coloured by outcome —
    green all guarantees held, amber a guarantee failed, red diverged, grey error — with their labels (shown
    on hover), and the arm's base as a box at the origin."""
    rec = rr.RecordingStream(APP_ID + "_sweep")
    rec.save(str(path), default_blueprint=goal_map_blueprint(sorted(points)))
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("base", rr.Boxes3D(centers=[[0.0, 0.0, BASE_HALF_SIZE[2]]], half_sizes=[BASE_HALF_SIZE],
                               colors=[[90, 90, 100]], labels=["base"], fill_mode="solid"), static=True)  # fmt: skip
    rec.log("legend", rr.TextDocument("Each point is a goal, coloured by its worst run: green = every guarantee "
                                      "held, amber = a guarantee failed, red = diverged, grey = error. Hover for "
                                      "the counts."), static=True)  # fmt: skip
    for name, entries in points.items():
        if not entries:
            continue
        positions = np.array([p for p, _, _ in entries], dtype=float)
        colors = np.array([OUTCOME_COLORS.get(o, OUTCOME_COLORS["error"]) for _, o, _ in entries], dtype=np.uint8)
        labels = [label for _, _, label in entries]
        rec.log(f"goals/{name}", rr.Points3D(positions, colors=colors, radii=0.025, labels=labels,
                                             show_labels=False), static=True)  # fmt: skip
    rec.flush()
    rec.disconnect()
