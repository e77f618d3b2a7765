"""Rerun: the blueprint, batched scalar logging of ticks, and `.rrd` recordings.

Every rerun call of the project lives here (the API moves between releases). Scalars are buffered and
sent with `send_columns` in blocks, which costs a few µs per tick instead of ~40 µs per `rr.log` call.
Entity paths are a contract shared by `run --record` and the web app: `plots/V`, `plots/Vdot`, `plots/mu`,
`plots/epsilon`; also `plots/tau` (7 joints), `timing/step_us`, `timing/solve_us`, `pose/tool`,
`pose/reference`, `pose/goal` (positions, m) and `events/log` (controller switches, resets, notices).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .session import Tick

APP_ID = "passivity_cbf"
TIMELINE = "sim_time"
SCALARS = {  # entity path -> per-tick width
    "plots/V": 1, "plots/Vdot": 1, "plots/mu": 1, "plots/epsilon": 1, "plots/tau": 7,
    "timing/step_us": 1, "timing/solve_us": 1, "pose/tool": 3, "pose/reference": 3, "pose/goal": 3,
}  # fmt: skip


def blueprint() -> rrb.Blueprint:
    """Three time-series views (V, V̇, μ against ε) over tabs with τ and the step time."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TimeSeriesView(name="Storage V (J)", origin="/plots", contents="/plots/V"),
                rrb.TimeSeriesView(name="V̇ (W)", origin="/plots", contents="/plots/Vdot"),
                rrb.TimeSeriesView(name="Manipulability μ and ε", origin="/plots",
                                   contents=["/plots/mu", "/plots/epsilon"]),  # fmt: skip
            ),
            rrb.Vertical(
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Torque τ (N·m)", origin="/plots", contents="/plots/tau"),
                    rrb.TimeSeriesView(name="Step time (µs)", origin="/timing"),
                    rrb.TimeSeriesView(name="Positions (m)", origin="/pose"),
                ),
                rrb.TextLogView(name="Events", origin="/events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def file_recording(path: str | Path) -> rr.RecordingStream:
    """A recording stream that writes to `path` (an `.rrd`), with the blueprint."""
    rec = rr.RecordingStream(APP_ID)
    rec.save(str(path), default_blueprint=blueprint())
    _log_styles(rec)
    return rec


def memory_recording() -> tuple[rr.RecordingStream, object]:
    """A recording stream held in memory; `storage.drain_as_bytes()` is one complete `.rrd`."""
    rec = rr.RecordingStream(APP_ID)
    storage = rec.memory_recording()
    rec.send_blueprint(blueprint())
    _log_styles(rec)
    return rec, storage


def _log_styles(rec: rr.RecordingStream) -> None:
    styles = {"plots/V": ("V", [66, 135, 245]), "plots/Vdot": ("V̇", [230, 120, 30]),
              "plots/mu": ("μ", [40, 170, 90]), "plots/epsilon": ("ε", [220, 40, 40])}  # fmt: skip
    for path, (name, color) in styles.items():
        rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
    rec.log("plots/tau", rr.SeriesLines(names=[f"τ{i + 1}" for i in range(7)]), static=True)


def log_event(recs: list[rr.RecordingStream], t: float, text: str, level: str = "INFO") -> None:
    """A text event (controller switch, reset, notice) at simulated time t."""
    for rec in recs:
        rec.set_time(TIMELINE, duration=t)
        rec.log("events/log", rr.TextLog(text, level=level))


class TickBuffer:
    """Collects ticks and sends them to one or more recordings as columns, `block` ticks at a time.

    `every` decimates (1 = every tick). Not thread-safe: one thread adds and flushes.
    """

    def __init__(self, block: int = 100, every: int = 1) -> None:
        self.block = block
        self.every = every
        self._count = 0
        self._t: list[float] = []
        self._rows: dict[str, list] = {path: [] for path in SCALARS}

    def __len__(self) -> int:
        return len(self._t)

    def add(self, tick: Tick, epsilon: float) -> bool:
        """Buffer one tick (or skip it when decimating); True when a block is full."""
        self._count += 1
        if (self._count - 1) % self.every:
            return False
        c, rows = tick.command, self._rows
        self._t.append(tick.t)
        rows["plots/V"].append(c.V)
        rows["plots/Vdot"].append(c.Vdot)
        rows["plots/mu"].append(c.mu)
        rows["plots/epsilon"].append(epsilon)
        rows["plots/tau"].append(c.tau)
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
                rr.send_columns(path, indexes=[times], columns=columns, recording=rec)
        self._t.clear()
        for rows in self._rows.values():
            rows.clear()
