"""Compare mode, headless: the four controllers from the same start toward the same goal, their table (the
paper's) and one `.rrd` with the compare blueprint.

Each controller is an ordinary single run of the same `RunSpec` with only `controller` changed, run one after
another: its summary equals `passivity-cbf run --controller NAME` with the same options (the runs share
nothing but the recording they write into, each under `compare/<controller>/`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers import CONTROLLER_NAMES

from .. import telemetry
from ..world.session import Tick
from .runspec import RunSpec, execute


@dataclass
class Trace:
    """What the paper's figures plot of one run, one entry a tick: time s, μ, V J, V̇ W, ‖τ‖ N·m."""

    t: list[float] = field(default_factory=list)
    mu: list[float] = field(default_factory=list)
    V: list[float] = field(default_factory=list)
    Vdot: list[float] = field(default_factory=list)
    tau_norm: list[float] = field(default_factory=list)

    def add(self, tick: Tick) -> None:
        c = tick.command
        self.t.append(tick.t)
        self.mu.append(c.mu)
        self.V.append(c.V)
        self.Vdot.append(c.Vdot)
        self.tau_norm.append(float(np.linalg.norm(c.tau)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(getattr(self, name), dtype=float) for name in ("t", "mu", "V", "Vdot", "tau_norm")}


@dataclass(frozen=True)
class CompareResult:
    """Each controller's run summary (DESIGN §7) and trace, in the order they ran."""

    summaries: dict[str, dict]
    traces: dict[str, Trace]
    epsilon: float


def run_compare(spec: RunSpec, controllers: Sequence[str] = CONTROLLER_NAMES, record: Path | None = None,
                on_progress: Callable[[str, float, float], None] | None = None) -> CompareResult:  # fmt: skip
    """Run `spec` once per controller (only `controller` changed); with `record`, all of them into one `.rrd`
    under `compare/<controller>/` with the compare blueprint. `on_progress(controller, simulated_s, wall_s)`."""
    rec = telemetry.file_recording(record, compare=list(controllers)) if record is not None else None
    summaries, traces = {}, {}
    for name in controllers:
        one = dataclasses.replace(spec, controller=name)
        trace, buffer = Trace(), telemetry.TickBuffer(block=500, prefix=telemetry.compare_prefix(name))

        def on_tick(tick: Tick, trace: Trace = trace, buffer: telemetry.TickBuffer = buffer) -> None:
            trace.add(tick)
            if rec is not None and buffer.add(tick, one.epsilon):
                buffer.flush([rec])

        def progress(sim_s: float, wall_s: float, name: str = name) -> None:
            if on_progress is not None:
                on_progress(name, sim_s, wall_s)

        summaries[name] = execute(one, on_tick=on_tick, on_progress=progress)
        traces[name] = trace
        if rec is not None:
            buffer.flush([rec])
            if summaries[name]["diverged"]:
                telemetry.log_event([rec], summaries[name]["diverged_at_s"], f"{name} diverged", level="ERROR")
    if rec is not None:
        rec.flush()
        rec.disconnect()
    return CompareResult(summaries, traces, spec.epsilon)


def outcome(summary: dict) -> str:
    """'diverges at 0.61 s (joint speed)' or 'bounded', as the paper's table says it."""
    if summary["diverged"]:
        return f"diverges at {summary['diverged_at_s']:.2f} s ({summary['divergence']})"
    return "bounded"


def paper_table(summaries: dict[str, dict]) -> str:
    """The paper's table as Markdown: one row a controller, its guarantees and outcome."""

    def num(x: float | None, fmt: str = ".3g") -> str:
        return "n/a" if x is None else format(x, fmt)

    lines = ["| controller | min μ / ε | steps with μ < ε | steps with V̇ > 1e-6 | max V̇ (W) | V start → end (J) | "
             "max ‖τ‖∞ (N·m) | outcome |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, s in summaries.items():
        lines.append(f"| `{name}` | {num(s['min_mu'] / s['epsilon'] if s['min_mu'] is not None else None, '.4f')} | "
                     f"{s['steps_mu_below_eps']} | {s['steps_vdot_positive']} | {num(s['max_vdot'])} | "
                     f"{num(s['v_start'])} → {num(s['v_end'])} | {num(s['max_abs_tau'])} | {outcome(s)} |")  # fmt: skip
    return "\n".join(lines)
