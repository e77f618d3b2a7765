"""Rerun: the entity paths, the blueprints, batched scalar logging of ticks and `.rrd` recordings.

Both wings log through here: the studies' `run --record`, `paper` and `sweep`, and the web app's live
stream and recordings (`app.web.live_telemetry`, which adds the Rerun server and the telemetry thread).
Scalars are buffered and sent with `send_columns` in blocks, which costs a few µs per tick instead of
~40 µs per `rr.log` call.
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

import itertools
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controllers import Command

from .palette import CONTROLLER_COLORS, EPSILON_COLOR
from .world.session import Tick, stacked

APP_ID = "passivity_cbf"
TIMELINE = "sim_time"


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
        log_styles(rec)
    for controller in compare or ():
        log_styles(rec, controller)
    return rec


def log_styles(rec: rr.RecordingStream, controller: str | None = None) -> None:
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
    `compare/<controller>/`). Ticks are turned into columns `BATCH` at a time (`tick_columns`), so a tick costs
    one append here and a share of a few numpy calls, and the buffer holds columns, not ticks. Not thread-safe:
    one thread adds and flushes.
    """

    def __init__(self, block: int = 100, every: int = 1, prefix: str = "") -> None:
        self.block = block
        self.every = every
        self.prefix = prefix
        self._count = 0
        self._size = 0
        self._pending: list[tuple[Tick, float, float]] = []  # (tick, its time on the timeline, ε) not yet columns
        self._chunks: list[dict[str, np.ndarray]] = []

    def __len__(self) -> int:
        return self._size

    def add(self, tick: Tick, epsilon: float, t: float | None = None) -> bool:
        """Buffer one tick (or skip it when decimating); True when a block is full.

        `t` overrides the tick's simulated time on the timeline (the web app's clock runs on across resets).
        """
        self._count += 1
        if (self._count - 1) % self.every:
            return False
        if self._pending and tick.terms.layout.dtype is not self._pending[0][0].terms.layout.dtype:
            self._chunks.append(tick_columns(self._pending))  # another arm (a robot switch): columns of its own width
            self._pending = []
        self._pending.append((tick, tick.t if t is None else t, epsilon))
        self._size += 1
        if len(self._pending) >= BATCH:
            self._chunks.append(tick_columns(self._pending))
            self._pending = []
        return self._size >= self.block

    def flush(self, recs: list[rr.RecordingStream]) -> None:
        """Send what is buffered to every recording and clear the buffer."""
        if not self._size:
            return
        if self._pending:
            self._chunks.append(tick_columns(self._pending))
        # Consecutive chunks of one arm's width are sent together (one run unless the robot was switched).
        for _, run in itertools.groupby(self._chunks, key=lambda chunk: chunk["plots/tau"].shape[1]):
            chunks = list(run)
            columns = {path: np.concatenate([chunk[path] for chunk in chunks]) for path in chunks[0]}
            times = rr.TimeColumn(TIMELINE, duration=columns.pop(TIMELINE))
            for path, values in columns.items():
                values = rr.Scalars.columns(scalars=np.where(np.isfinite(values), values, np.nan))
                for rec in recs:
                    rr.send_columns(self.prefix + path, indexes=[times], columns=values, recording=rec)
        self._pending, self._chunks, self._size = [], [], 0


BATCH = 50  # ticks a `TickBuffer` turns into columns at once


def tick_columns(rows: list[tuple[Tick, float, float]]) -> dict[str, np.ndarray]:
    """The scalar series of ticks given as (tick, time on the timeline, ε): one array (k, width) per entity path (width
    1 as (k,)), and their times under `TIMELINE`. By transposition (Tick and Command are tuples) and one stack of the
    ticks' `Terms` buffers: a few C-level passes instead of a Python loop per field and tick."""
    ticks, times, epsilon = zip(*rows)
    fields = dict(zip(Tick._fields, zip(*ticks)))
    commands = dict(zip(Command._fields, zip(*fields["command"])))
    terms = fields["terms"]
    layout, k = terms[0].layout, len(ticks)
    packed = stacked([t.packed for t in terms])
    nv = layout.slices["q"][2][0]
    no_torque = np.zeros(nv)
    tau_ext = stacked([no_torque if e is None else e for e in fields["tau_ext_estimate"]])
    start, stop, _ = layout.slices["Jbar"]
    jbar_linear = packed[:, start:stop].reshape(k, nv, 6)[:, :, :3]
    start, stop, _ = layout.slices["p"]
    return {
        TIMELINE: _floats(times, k),
        "plots/V": _floats(commands["V"], k),
        "plots/Vdot": _floats(commands["Vdot"], k),
        "plots/mu": _floats(commands["mu"], k),
        "plots/epsilon": _floats(epsilon, k),
        "plots/tau": stacked(commands["tau"]),
        "plots/supplied_energy": _floats(fields["supplied_energy"], k),
        "plots/passivity_margin": _floats(fields["passivity_margin"], k),
        "plots/external_force": (tau_ext[:, None, :] @ jbar_linear)[:, 0],  # J̄ᵀτ̂, linear part (`tool_force`)
        "plots/external_torque": tau_ext,
        "timing/step_us": _floats(fields["step_time_s"], k) * 1e6,
        "timing/solve_us": _floats(commands["solve_time_s"], k) * 1e6,
        "pose/tool": packed[:, start:stop].copy(),
        "pose/reference": stacked([r.p for r in fields["reference"]]),
        "pose/goal": stacked([g.p for g in fields["goal"]]),
    }  # fmt: skip


def _floats(values: tuple[float, ...], k: int) -> np.ndarray:
    return np.fromiter(values, float, k)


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
