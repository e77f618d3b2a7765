"""A headless closed-loop run and its summary (DESIGN §7): what `passivity-cbf run` does."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from controllers import Command, Params
from controllers.observer import DisturbanceFilter, tool_force_distances
from controllers.robot import TermsLayout
from controllers.sampling import min_sampling_margin

from ..world.drag import MAX_FORCE_N, Spring
from ..world.ledger import ENERGY_FLOOR_J
from ..world.session import RELEASE, Session, Tick, stacked

VDOT_TOLERANCE = 1e-6  # V̇ above this counts as a passivity violation, W
MU_TOLERANCE = 1e-6  # μ below ε by more than this counts (the CBF holds μ at ε up to solver round-off)
MU_RECOVERED = 0.98  # μ ≥ this · ε counts as holding the barrier again after a disturbance


@dataclass(frozen=True)
class Push:
    """A scripted disturbance: a world-frame force (N) on the tool point from simulated time `t` (s) for
    `duration` s. It starts on the first tick whose start time is within half a control period of `t`."""

    t: float
    force: tuple[float, float, float]
    duration: float = 0.2

    def to_dict(self) -> dict:
        return {"t_s": self.t, "force_n": list(self.force), "duration_s": self.duration}


@dataclass(frozen=True)
class Drag:
    """A scripted mouse-spring pull on the last link (the page's Ctrl-drag, as a script): grabbed at the tool
    point at simulated time `t` (s), its target moved by `offset` (m, world frame) over `ramp` s, held there for
    `hold` s, then let go. The spring is MuJoCo's (`app/world/drag.py`), its force capped at `max_force` N."""

    t: float
    offset: tuple[float, float, float]
    max_force: float = MAX_FORCE_N
    ramp: float = 0.3
    hold: float = 1.0

    @property
    def end(self) -> float:
        return self.t + self.ramp + self.hold

    def to_dict(self) -> dict:
        return {"t_s": self.t, "offset_m": list(self.offset), "max_force_n": self.max_force, "ramp_s": self.ramp,
                "hold_s": self.hold}  # fmt: skip


_SOLVED = ("solved", "none")  # qp_status values that are not a QP failure
CHUNK = 1000  # ticks whose figures `RunStats` folds at once


def _fmax(current: float, values: np.ndarray) -> float:
    """max(current, values), NaN ignored (as Python's running max(current, x) ignores a NaN x)."""
    return float(np.fmax(current, np.fmax.reduce(values))) if values.size else current


def _fmin(current: float, values: np.ndarray) -> float:
    return float(np.fmin(current, np.fmin.reduce(values))) if values.size else current


@dataclass
class RunStats:
    """Streaming statistics of a run, one `add` per tick.

    `add` only keeps the tick; every `CHUNK` ticks they are folded into the figures below with numpy and
    one compiled call for each per-state figure (the sampling margin, the estimate's force error): folding
    tick by tick in Python cost ~12 µs a tick, a tenth of one. Read the figures after `fold()` (`summarize`
    and `recovery` fold first)."""

    steps: int = 0
    min_mu: float = math.inf
    steps_mu_below_eps: int = 0
    max_vdot: float = -math.inf
    steps_vdot_positive: int = 0
    max_v_increase: float = -math.inf
    v_start: float = math.nan
    v_last: float = math.nan
    qp_failures: int = 0
    fallback_steps: int = 0
    relaxed_steps: int = 0
    max_abs_tau: float = 0.0
    joint_limit_steps: int = 0
    min_sampling_margin: float = math.inf
    saturated_steps: int = 0
    max_passivity_margin: float = -math.inf  # max L, J (passivity ledger)
    max_abs_supplied_energy: float = 0.0  # max |S|, J
    supplied_energy_last: float = 0.0
    max_joint_speed: float = 0.0  # max_i |v_i|, rad/s
    max_kinetic_energy: float = 0.0  # ½ vᵀ M v, J
    max_reference_gap: float = 0.0  # max ‖p_r − p‖, the reference's distance from the tool, m
    max_force_error: float = 0.0  # the observer's tool-force error beyond its designed lag, N (Tick)
    step_times_s: list[np.ndarray] = field(default_factory=list)  # per tick, in chunks
    _ideal: DisturbanceFilter | None = None  # the ideal observer of the force error (`_fold_force_error`)
    _ideal_pending: tuple | None = None  # the last folded tick's (row, τ_applied, dt, params), stepped with the next v
    mus: list[np.ndarray] = field(default_factory=list)  # μ per tick, in chunks, for the recovery figures
    _ticks: list[tuple[Tick, float]] = field(default_factory=list)  # (tick, ε) not folded yet

    def add(self, tick: Tick, epsilon: float) -> None:
        self._ticks.append((tick, epsilon))
        if len(self._ticks) >= CHUNK:
            self.fold()

    def fold(self) -> None:
        """Fold the ticks added since the last fold into the figures."""
        if not self._ticks:
            return
        ticks, epsilon = zip(*self._ticks)
        ticks, epsilon = list(ticks), np.array(epsilon)
        # Columns by transposition (Tick and Command are tuples): one C-level pass instead of a loop per field.
        tick_columns = dict(zip(Tick._fields, zip(*ticks)))
        columns = dict(zip(Command._fields, zip(*tick_columns["command"])))
        V, mu, Vdot = (np.array(columns[name], dtype=float) for name in ("V", "mu", "Vdot"))
        if self.steps == 0:
            self.v_start = float(V[0])
            increases = V[1:] - V[:-1]
        else:
            increases = V - np.concatenate(([self.v_last], V[:-1]))
        self.max_v_increase = _fmax(self.max_v_increase, increases)
        self.v_last = float(V[-1])
        self.steps += V.shape[0]
        self.min_mu = _fmin(self.min_mu, mu)
        self.steps_mu_below_eps += int(np.count_nonzero(mu < epsilon - MU_TOLERANCE))
        self.max_vdot = _fmax(self.max_vdot, Vdot)
        self.steps_vdot_positive += int(np.count_nonzero(Vdot > VDOT_TOLERANCE))
        self.qp_failures += sum(status not in _SOLVED for status in columns["qp_status"])
        self.fallback_steps += sum(columns["fallback"])
        self.relaxed_steps += sum(columns["relaxed"])
        self.max_abs_tau = _fmax(self.max_abs_tau, np.abs(np.concatenate(columns["tau"])))
        self.joint_limit_steps += sum(tick_columns["joint_limit"])
        self.saturated_steps += sum(tick_columns["saturated"])
        L, S, step_time = (np.array(tick_columns[name], dtype=float)
                           for name in ("passivity_margin", "supplied_energy", "step_time_s"))  # fmt: skip
        self.max_passivity_margin = _fmax(self.max_passivity_margin, L)  # NaN never becomes the maximum
        self.max_abs_supplied_energy = _fmax(self.max_abs_supplied_energy, np.abs(S))
        self.supplied_energy_last = float(S[-1])
        self._fold_states(tick_columns)
        self.step_times_s.append(step_time)
        self.mus.append(mu)
        self._ticks = []

    def _fold_states(self, ticks: dict[str, tuple]) -> None:
        """The figures of the ticks' states (`ticks`: their columns, by `Tick` field): joint speed, kinetic energy and
        the reference's distance from the tool (from `Terms`), the sampling margin (one compiled call per run of
        equal settings) and the estimate's force error (`_fold_force_error`)."""
        terms = ticks["terms"]
        layout = terms[0].layout
        packed = stacked([t.packed for t in terms])
        self.max_joint_speed = _fmax(self.max_joint_speed, packed[:, layout.slices["max_speed"][0]])
        self.max_kinetic_energy = _fmax(self.max_kinetic_energy, packed[:, layout.slices["kinetic_energy"][0]])
        gap = stacked([reference.p for reference in ticks["reference"]]) - packed[:, slice(*layout.slices["p"][:2])]
        self.max_reference_gap = _fmax(self.max_reference_gap, np.linalg.norm(gap, axis=1))
        start = 0
        settings = zip(ticks["params"], ticks["dt"])
        for _, group in itertools.groupby(settings, key=lambda setting: (id(setting[0]), setting[1])):
            stop = start + sum(1 for _ in group)
            first = ticks["params"][start]
            if first is not None:
                margin = min_sampling_margin(packed[start:stop], layout, first, ticks["dt"][start])
                self.min_sampling_margin = _fmin(self.min_sampling_margin, np.array([margin]))
            start = stop
        self._fold_force_error(ticks, packed, layout)

    def _fold_force_error(self, ticks: dict[str, tuple], packed: np.ndarray, layout: TermsLayout) -> None:
        """The observer's tool-force error against an ideal observer: its own filter fed the plant's true unmodelled
        torque M (v_next − v)/dt + C v + g − τ_applied of each tick. That needs the next tick's v, so a chunk's last
        tick is stepped with the next chunk (a run's last tick never is: no later estimate is compared)."""
        count = packed.shape[0]
        if self._ideal is None:
            self._ideal = DisturbanceFilter(ticks["terms"][0].v.shape[0])
        last = (packed[-1:].copy(), [ticks["tau_applied"][-1]], [ticks["dt"][-1]], [ticks["params"][-1]])
        pending, self._ideal_pending = self._ideal_pending, last
        v = np.ascontiguousarray(packed[:, slice(*layout.slices["v"][:2])])
        if pending is None:  # the run's first chunk: its first tick reads the filter's start
            first = self._ideal.prediction[None].copy()
        else:
            row, tau, dt, params = pending
            first = self._step_ideal(row, layout, v[:1], tau, dt, params)
        # Only a run's last tick can lack `tau_applied` (it diverged), and it is never stepped.
        ideals = np.concatenate((first, self._step_ideal(packed[:-1], layout, v[1:], ticks["tau_applied"][:-1],
                                                         ticks["dt"][:-1], ticks["params"][:-1])))  # fmt: skip
        estimates = ticks["tau_ext_estimate"]
        seen = [i for i, estimate in enumerate(estimates) if estimate is not None]
        if len(seen) == count:
            rows, estimates = packed, stacked(estimates)
        elif seen:
            rows, estimates, ideals = packed[seen], stacked([estimates[i] for i in seen]), ideals[seen]
        else:
            return
        self.max_force_error = _fmax(self.max_force_error, tool_force_distances(rows, layout, estimates, ideals))

    def _step_ideal(self, packed: np.ndarray, layout: TermsLayout, v_next: np.ndarray, tau: Sequence[np.ndarray],
                    dt: Sequence[float], params: Sequence[Params]) -> np.ndarray:  # fmt: skip
        """The ideal observer stepped over ticks with `Terms` rows `packed`, end velocities `v_next`, applied torques
        `tau`, periods `dt` and parameters `params`."""
        if not tau:
            return np.zeros((0, v_next.shape[1]))
        return self._ideal.steps_unmodelled(packed, layout, v_next, stacked(tau), np.array(dt),
                                            np.array([p.observer_gain for p in params]))  # fmt: skip

    def recovery(self, dt: float, epsilon: float, windows: Sequence[tuple[float, float]]) -> dict:
        """μ after disturbances: `mu_settled_after_s`, the earliest time from which μ ≥ MU_RECOVERED ε on every
        later step (the run's end if the last step is below); `mu_recovery_s`, how long after the last
        disturbance ended that was (0 without one; a payload is a disturbance from t = 0 that never ends, so
        its window ends at 0); `min_mu_disturbed`, the least μ while a push or drag acted (None without); `mu_start`,
        μ on the first step (below ε the run starts outside the safe set, which the barrier enters, not keeps)."""
        self.fold()
        mu = np.concatenate(self.mus) if self.mus else np.zeros(0)
        below = np.flatnonzero(mu < MU_RECOVERED * epsilon)
        settled = 0.0 if below.size == 0 else (below[-1] + 1) * dt
        last_end = max((end for _, end in windows), default=None)
        during = [mu[int(round(a / dt)) : int(round(b / dt))] for a, b in windows if b > a]
        during = [d for d in during if d.size]
        return {"mu_settled_after_s": settled,
                "mu_recovery_s": 0.0 if last_end is None else max(0.0, settled - last_end),
                "min_mu_disturbed": float(min(d.min() for d in during)) if during else None,
                "mu_start": float(mu[0]) if mu.size else None}  # fmt: skip

    @property
    def max_passivity_margin_rel(self) -> float:
        """max L over the energy in play, max(V(t₀), max |S|, 1e-3 J)."""
        V0 = self.v_start if math.isfinite(self.v_start) else 0.0
        return self.max_passivity_margin / max(V0, self.max_abs_supplied_energy, ENERGY_FLOOR_J)


def summarize(session: Session, stats: RunStats, diverged_at: float | None, wall_s: float,
              divergence: str | None = None) -> dict:  # fmt: skip
    """The run summary: every DESIGN §7 field, JSON-safe (non-finite numbers become null)."""
    stats.fold()
    us = np.concatenate(stats.step_times_s) * 1e6 if stats.step_times_s else np.full(1, np.nan)
    tool_p = session.robot.tool_pose(session.sim.state()[0]).translation
    reference_error = float(np.linalg.norm(tool_p - session.reference.p))
    summary = {
        "robot": session.description.name,
        "controller": session.controller_name,
        "scenario": session.scenario.name,
        "duration_s": stats.steps * session.dt,
        "control_rate_hz": session.control_rate,
        "sim_dt_s": session.sim.timestep,
        "integrator": session.integrator,
        "steps": stats.steps,
        "epsilon": session.params.epsilon,
        "min_mu": stats.min_mu,
        "steps_mu_below_eps": stats.steps_mu_below_eps,
        "max_vdot": stats.max_vdot,
        "steps_vdot_positive": stats.steps_vdot_positive,
        "max_v_increase": stats.max_v_increase if stats.steps > 1 else 0.0,
        "v_start": stats.v_start,
        "v_end": stats.v_last,
        "qp_failures": stats.qp_failures,
        "fallback_steps": stats.fallback_steps,
        "relaxed_steps": stats.relaxed_steps,
        "max_abs_tau": stats.max_abs_tau,
        "joint_limit_steps": stats.joint_limit_steps,
        "min_sampling_margin": stats.min_sampling_margin,
        "saturated_steps": stats.saturated_steps,
        "max_passivity_margin": stats.max_passivity_margin,
        "max_passivity_margin_rel": stats.max_passivity_margin_rel,
        "max_abs_supplied_energy": stats.max_abs_supplied_energy,
        "supplied_energy_end": stats.supplied_energy_last,
        "max_joint_speed": stats.max_joint_speed,
        "max_kinetic_energy": stats.max_kinetic_energy,
        "max_external_force_estimate_error": stats.max_force_error,
        "payload_estimate_kg": session.payload.mass,  # m̂ at the end (controllers/payload.py)
        "max_model_payload_kg": session.most_payload_carried,  # the most the model carried of it
        "max_reference_gap_m": max(stats.max_reference_gap, reference_error),  # over the ticks and the end state
        "plant": session.sim.plant.as_dict(),
        "qp_torque_limits": session.qp_torque_limits,
        "final_goal_position_error_m": float(np.linalg.norm(tool_p - session.goal.p)),
        "final_reference_position_error_m": reference_error,
        "diverged": diverged_at is not None,
        "diverged_at_s": diverged_at,
        "divergence": divergence,
        "step_time_us": {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())},
        "goal_position_m": session.goal.p.tolist(),
        "params": {name: getattr(session.params, name) for name in session.params.__dataclass_fields__},
        "wall_time_s": wall_s,
    }
    return _json_safe(summary)


def _json_safe(value):
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def run(session: Session, duration_s: float, on_tick: Callable[[Tick], None] | None = None,
        on_progress: Callable[[float, float], None] | None = None, pushes: Sequence[Push] = (),
        drags: Sequence[Drag] = ()) -> dict:  # fmt: skip
    """Run the session for `duration_s` of simulated time (or until it diverges) and summarise it.

    `on_tick` sees every tick (telemetry); `on_progress(simulated_s, wall_s)` is called about once a second.
    `pushes` are handed to the session (`Session.request(push=...)`) just before the tick they start on; a push
    that starts while another still acts replaces it. `drags` grab the tool point on the tick that starts within
    half a control period of their `t` and move the spring's target each tick. The summary lists both (`pushes`,
    `drags`), each with the simulated time it actually started (`started_at_s`, null if the run ended first),
    and the recovery figures of `RunStats.recovery` over their windows (and the payload's, from t = 0).
    """
    stats = RunStats()
    n_steps = max(1, round(duration_s * session.control_rate))
    schedule = sorted(pushes, key=lambda p: p.t)
    started: list[float | None] = [None] * len(schedule)
    pulls = sorted(drags, key=lambda d: d.t)
    pulled: list[float | None] = [None] * len(pulls)
    grab: tuple[int, Drag, int, np.ndarray, np.ndarray] | None = None  # (grab id, drag, body, local point, point)
    next_push = next_drag = 0
    half_tick = 0.5 / session.control_rate
    start = last_report = time.perf_counter()
    diverged_at = divergence = None
    for _ in range(n_steps):
        now_s = session.time
        while next_push < len(schedule) and schedule[next_push].t <= now_s + half_tick:
            push = schedule[next_push]
            session.request(push=np.array(push.force, dtype=float), push_duration=push.duration)
            started[next_push] = now_s
            next_push += 1
        if grab is None and next_drag < len(pulls) and pulls[next_drag].t <= now_s + half_tick:
            grab = (next_drag + 1, pulls[next_drag], *session.sim.tool_grab())
            pulled[next_drag] = now_s
            next_drag += 1
        if grab is not None:
            grab = _pull(session, grab, pulled[next_drag - 1], now_s)
        tick = session.tick()
        stats.add(tick, session.params.epsilon)
        if on_tick is not None:
            on_tick(tick)
        if tick.diverged:
            diverged_at, divergence = tick.t, tick.divergence
            break
        now = time.perf_counter()
        if on_progress is not None and now - last_report >= 1.0:
            on_progress(session.time, now - start)
            last_report = now
    summary = summarize(session, stats, diverged_at, time.perf_counter() - start, divergence)
    summary["pushes"] = [push.to_dict() | {"started_at_s": t} for push, t in zip(schedule, started)]
    summary["drags"] = [drag.to_dict() | {"started_at_s": t} for drag, t in zip(pulls, pulled)]
    windows = [(t, t + p.duration) for p, t in zip(schedule, started) if t is not None]
    windows += [(t, t + d.ramp + d.hold) for d, t in zip(pulls, pulled) if t is not None]
    if session.sim.plant.payload_kg > 0:
        windows.append((0.0, 0.0))
    summary.update(_json_safe(stats.recovery(session.dt, session.params.epsilon, windows)))
    return summary


def _pull(session: Session, grab: tuple, started_at: float, now_s: float) -> tuple | None:
    """Move a scripted drag's spring target for the tick starting at `now_s` (or let go at its end); the grab for
    the next tick, None once released."""
    grab_id, drag, body, local, point = grab
    elapsed = now_s - started_at
    if elapsed >= drag.ramp + drag.hold:
        session.request(drag=RELEASE)
        return None
    target = point + min(1.0, elapsed / drag.ramp) * np.asarray(drag.offset, dtype=float)
    session.request(drag=Spring(grab_id, body, local, target, max_force=drag.max_force))
    return grab
