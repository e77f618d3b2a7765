"""The web app's control thread: one `Session` (or, in compare mode, one per controller) ticked in real time
against the wall clock.

Ticks are paced by `time.perf_counter`: the thread sleeps (releasing the GIL) when it is ahead, catches
up a bounded backlog when it is behind, and drops a backlog older than `max_lag_s` (counted). It does no
rendering or logging: it only appends cheap records to a queue bounded in bytes that the telemetry
thread drains (if that thread stalls, the oldest records are dropped and counted; a loop that is behind
schedule anyway waits for it instead, `BACKPRESSURE_BYTES`), and publishes the
latest `Tick` for the render thread. A divergence resets that arm to q₀ with a notice.

Compare mode (`set_compare`) runs four arms, one per controller, from the same q₀ and reference start, in
one thread: each tick steps them in turn, so the goal, parameters, pushes and resets reach all four on the
same tick. Each arm keeps its own counters; leaving compare mode keeps the selected controller's arm.

Other threads change the session only through `LiveLoop`'s methods (which go through `Session.request`).
"""

from __future__ import annotations

import collections
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from controllers import CONTROLLER_NAMES, Goal, Params, check_controller

from ..world.drag import Spring
from ..world.plant import PlantOptions
from ..world.robots import RobotError, get_scenario, load_robot
from ..world.session import RELEASE, Session, Tick, motor_limits_option
from .handover import BoundedQueue

STATS_WINDOW_S = 1.0  # status statistics are over the last second of wall time
SPIN_BELOW_S = 0.002  # waits shorter than this are spent yielding, not sleeping
_RING = 4096  # ticks kept for statistics (> 1 s at 1 kHz)
QUEUE_BYTES = 64 * 2**20  # telemetry hand-over budget: ~10 s of samples at 1 kHz
BACKPRESSURE_BYTES = QUEUE_BYTES // 8  # behind schedule with this much queued, the loop waits for telemetry…
TELEMETRY_WAIT_S = 0.1  # …this long at most (the telemetry thread drains every 0.05 s)
SAMPLE_OBJECT_BYTES = 2_600  # a sample's Python objects and small arrays besides its Terms buffer (tracemalloc)
EVENT_OBJECT_BYTES = 200


@dataclass(frozen=True, slots=True)
class Sample:
    """One tick for telemetry. `t` is the app's simulated clock, which keeps running across resets."""

    t: float
    tick: Tick
    epsilon: float
    arm: str | None = None  # compare mode: the arm's controller (its Rerun prefix); None outside it


@dataclass(frozen=True, slots=True)
class Event:
    """A notice, controller switch or reset, marked on the telemetry timeline at simulated time `t`."""

    t: float
    text: str
    level: str = "INFO"  # INFO, WARN or ERROR


@dataclass(frozen=True, slots=True)
class Notice:
    """A line of the page's notices: `count` identical consecutive notices collapse into one."""

    text: str
    level: str = "INFO"
    count: int = 1

    def line(self) -> str:
        """The notice as the page shows it: a warning sign unless INFO, the count when repeated."""
        return f"{'⚠ ' if self.level != 'INFO' else ''}{self.text}{f' (×{self.count})' if self.count > 1 else ''}"


@dataclass(frozen=True, slots=True)
class ArmStats:
    """One arm's counters and step time over the last `STATS_WINDOW_S` (compare mode shows one per column)."""

    controller: str
    step_median_us: float  # controller step (terms + controller), µs
    step_p99_us: float
    fallbacks: int  # ticks on the fallback torque (QP failures), since the arm started
    resets: int  # divergence resets
    errors: int  # control steps that raised (a bug); each one resets the arm


@dataclass(frozen=True, slots=True)
class LoopStats:
    """What the status panel shows about the loop, over the last `STATS_WINDOW_S` of wall time."""

    rate_hz: float  # achieved control rate
    realtime_factor: float  # simulated seconds per wall second
    step_median_us: float  # controller step (terms + controller), µs
    step_p99_us: float
    ticks: int  # since start
    dropped_ticks: int  # backlog dropped because the loop fell behind by more than max_lag_s
    telemetry_dropped: int  # samples and events dropped from the telemetry queue (its consumer stalled)
    fallbacks: int  # ticks on the fallback torque (QP failures), since start
    resets: int  # divergence resets, since start
    errors: int  # control steps that raised (a bug), since start; each one resets the arm
    paused: bool
    tick_median_us: float = float("nan")  # a whole loop tick (every arm: model, controller, plant), µs
    tick_p99_us: float = float("nan")
    arms: tuple[ArmStats, ...] = ()  # one per arm (four in compare mode), the selected one included


class Arm:
    """One simulated arm of the loop: its session, its latest tick and its own statistics.

    `label` is None outside compare mode and the arm's controller inside it (its Rerun prefix)."""

    def __init__(self, session: Session, label: str | None = None) -> None:
        self.session = session
        self.label = label
        self.latest: Tick | None = None  # the render thread reads this (one reference assignment per tick)
        self.step = np.full(_RING, np.nan)  # step time at the loop tick with the same ring index, s (NaN: none)
        self.fallbacks = self.resets = self.errors = self.saturated_ticks = 0
        self.last_error = ""

    def stats(self, recent: np.ndarray) -> ArmStats:
        """Counters, and step times over the loop ticks in `recent` (a mask of the ring) this arm ran."""
        steps = self.step[recent] * 1e6
        steps = steps[np.isfinite(steps)]
        n = steps.size
        return ArmStats(self.session.controller_name, float(np.median(steps)) if n else float("nan"),
                        float(np.percentile(steps, 99)) if n else float("nan"), self.fallbacks, self.resets,
                        self.errors)  # fmt: skip


class LiveLoop:
    """Runs `session` (in compare mode, four arms: `set_compare`) in its own thread at `session.control_rate` ticks
    per wall second. `session`, `latest` and `saturated_ticks` are the selected arm's."""

    def __init__(self, session: Session, max_lag_s: float = 0.05, queue_bytes: int = QUEUE_BYTES,
                 priority_boost: int = 10) -> None:  # fmt: skip
        self.arms: tuple[Arm, ...] = (Arm(session),)
        self._pending_arms: tuple[tuple[Arm, str | None], ...] | None = None  # a mode switch: (arm, its label)
        self._arms_lock = threading.Lock()
        self.priority_boost = priority_boost  # nice levels to raise the control thread by, when allowed
        self.priority_raised = False
        self.max_lag_s = max_lag_s
        self.clock = 0.0  # simulated s since start, across resets
        self.telemetry: BoundedQueue[Sample | Event] = BoundedQueue(queue_bytes, item_bytes)
        self.notices: collections.deque[Notice] = collections.deque(maxlen=6)
        self._notices_lock = threading.Lock()
        self.params = session.params
        self._params_lock = threading.Lock()
        self.controller_name = session.controller_name
        self.goal = session.goal
        self.plant: PlantOptions | None = None  # the latest plant asked for (every arm gets it at its next reset)
        self.next_robot: str | None = None  # a robot chosen on the page: every arm becomes it at the next reset
        self._wall = np.full(_RING, -np.inf)
        self._tick_time = np.zeros(_RING)
        self._count = 0
        self._dropped = 0
        self._paused = threading.Event()
        self._step_once = threading.Event()  # a reset while paused runs one tick
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        """Stop the thread (returns within `timeout` s: one tick is far shorter)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    # -- arms -------------------------------------------------------------------------------------

    @property
    def compare(self) -> bool:
        """Whether the loop runs one arm per controller."""
        return self.arms[0].label is not None

    @property
    def selected(self) -> Arm:
        """The arm of the selected controller (the only arm outside compare mode)."""
        arms = self.arms
        return next((arm for arm in arms if arm.label == self.controller_name), arms[0])

    @property
    def session(self) -> Session:
        """The selected arm's session."""
        return self.selected.session

    @property
    def latest(self) -> Tick | None:
        """The selected arm's latest tick."""
        return self.selected.latest

    @property
    def saturated_ticks(self) -> int:
        """Ticks on which a plant torque limit clipped the selected arm's τ."""
        return self.selected.saturated_ticks

    def set_compare(self, on: bool) -> None:
        """Enter compare mode (an arm per controller, all reset to q₀ and the reference start at the next tick)
        or leave it (the selected controller's arm carries on). The new sessions are built here, in the caller's
        thread, so the control thread only swaps them in."""
        with self._arms_lock:
            if on == (self._pending_arms[0][1] is not None if self._pending_arms else self.compare):
                return
            keep = self.selected
            if on:  # fresh counters for all four, so the table compares like with like
                self._pending_arms = tuple(
                    (Arm(keep.session if name == keep.session.controller_name else keep.session.sibling(name)), name)
                    for name in CONTROLLER_NAMES)  # fmt: skip
            else:
                self._pending_arms = ((keep, None),)
        self._step_once.set()
        off = f"compare mode off: {self.controller_name} carries on"
        self.notify("compare mode: the four controllers from q₀" if on else off)

    def _take_pending_arms(self) -> None:
        """Control thread: swap in the arms a mode switch built; entering compare mode resets all of them."""
        with self._arms_lock:
            pending, self._pending_arms = self._pending_arms, None
        if pending is None:
            return
        for arm, label in pending:
            arm.label = label
            arm.session.request(params=self.params, goal=self.goal, plant=self.plant, reset=label is not None)
        self.arms = tuple(arm for arm, _ in pending)

    def _each(self, **request: object) -> None:
        """The same request to every arm (and to the arms of a pending mode switch)."""
        with self._arms_lock:
            arms = self.arms + tuple(arm for arm, _ in self._pending_arms or ())
        for arm in arms:
            arm.session.request(**request)  # type: ignore[arg-type]

    # -- requests from other threads ----------------------------------------------------------------

    def notify(self, text: str, level: str = "INFO") -> None:
        """A notice for the page and the Rerun event log (thread-safe); on the page, a repeat of the latest
        notice only raises its count."""
        with self._notices_lock:
            last = self.notices[-1] if self.notices else None
            if last is not None and (last.text, last.level) == (text, level):
                self.notices[-1] = Notice(text, level, last.count + 1)
            else:
                self.notices.append(Notice(text, level))
        self.telemetry.put(Event(self.clock, text, level))  # the event log keeps every occurrence

    def set_controller(self, name: str) -> None:
        """Switch controller at the next tick; state, reference and goal carry over. In compare mode this only
        selects that controller's arm (the one the ledger panel shows and that stays on leaving)."""
        if name == self.controller_name:
            return
        if self.compare:
            check_controller(name)
            self.controller_name = name
            self.notify(f"selected {name}")
            return
        self.session.request(controller=name)
        self.controller_name = name
        self.notify(f"controller → {name}")
        self._log_ledger_restart()

    def update_params(self, **changes: float) -> Params:
        """Change some parameters at the next tick (ParamError if invalid). Locked, so two tabs moving
        two sliders at once both take effect."""
        with self._params_lock:
            self.params = self.params.with_(**changes)
            self._each(params=self.params)
            return self.params

    def set_goal(self, goal: Goal) -> None:
        self.goal = goal
        self._each(goal=goal)

    def push(self, force: np.ndarray, duration: float = 0.2) -> None:
        """A push on the tool; a refused one (non-finite, absurd) becomes a notice, never an exception."""
        try:
            self._each(push=force, push_duration=duration)
        except ValueError as err:
            self.notify(f"push refused: {err}", "WARN")
            return
        self.notify(f"push {np.round(force, 1).tolist()} N for {duration:g} s")

    def reset(self) -> None:
        """Arm to q₀ at the next tick; while paused, one tick runs at once so the page shows it. With a robot
        chosen since (`set_robot`), every arm becomes that robot, at its q₀, toward the same scenario's goal."""
        self._step_once.set()
        if self.next_robot is not None and self.next_robot != self.robot:
            self._switch_robot(self.next_robot)
        else:
            self._each(reset=True)
            self.notify("reset: arm to q₀, reference to its start pose, goal kept")
        self.next_robot = None
        self._log_ledger_restart()

    @property
    def robot(self) -> str:
        """The robot the arms are (its `load_robot` name)."""
        return self.session.description.name

    def set_robot(self, name: str) -> bool:
        """Choose the robot every arm becomes at the next reset; False (and a notice) if it cannot be loaded."""
        try:
            load_robot(name)
        except RobotError as err:
            self.notify(f"robot refused: {err}", "WARN")
            return False
        self.next_robot = name
        self.notify(f"robot → {name} at the next Reset" if name != self.robot else f"robot stays {name}")
        return True

    def _switch_robot(self, name: str) -> None:
        """Build the new robot's arms here (the caller's thread), in the current mode, and let the control thread
        swap them in; a plant option naming the old robot's motors names the new one's."""
        old = self.session
        scenario = get_scenario(old.scenario.name, name)
        plant = self.plant or old.plant
        if plant.torque_limits not in (None, "motors"):
            plant = PlantOptions(**(plant.as_dict() | {"torque_limits": motor_limits_option(name)}))
        self.plant = plant
        self.goal = Goal.from_rpy(scenario.goal_rpy, scenario.goal_position)
        labels = CONTROLLER_NAMES if self.compare else (None,)

        def arm(label: str | None) -> Arm:
            return Arm(Session(scenario, controller_name=label or self.controller_name, params=self.params,
                               control_rate=old.control_rate, sim_dt=old.sim_dt, integrator=old.integrator,
                               goal=self.goal, plant=plant, qp_torque_limits=old.qp_torque_limits))  # fmt: skip

        with self._arms_lock:
            self._pending_arms = tuple((arm(label), label) for label in labels)
        self.notify(f"robot → {name}: every arm at its q₀, goal {scenario.name}'s")

    def _log_ledger_restart(self) -> None:
        """Mark the session's own ledger restart (reset, controller switch) in the Rerun event log only."""
        self.telemetry.put(Event(self.clock, "passivity ledger restarted"))

    def restart_ledger(self) -> None:
        """Restart the passivity ledger at the current state (next tick)."""
        self._each(restart_ledger=True)
        self.notify("passivity ledger restarted")

    def set_plant(self, options: PlantOptions) -> None:
        """Plant options (model error, torque limits) for the next reset."""
        self.plant = options
        self._each(plant=options)
        self.notify(f"plant at the next reset: {options.describe()}")

    def drag(self, spring: Spring | None, arm: int | None = None) -> None:
        """Start or move (a `Spring`) or release (None) the mouse spring on arm number `arm` (None: the selected
        arm) at the next tick; an arm that a mode switch removed is ignored. No notice: the page sends ~20
        updates a second while dragging."""
        arms = self.arms
        if arm is not None and not 0 <= arm < len(arms):
            return
        target = self.selected if arm is None else arms[arm]
        target.session.request(drag=RELEASE if spring is None else spring)

    def pause(self, paused: bool) -> None:
        if paused == self._paused.is_set():
            return
        if paused:
            self._paused.set()
        else:
            self._paused.clear()
        self.notify("paused" if paused else "resumed")

    # -- statistics ---------------------------------------------------------------------------------

    def stats(self) -> LoopStats:
        """Rate and step-time percentiles over the last second (cheap enough for a few calls a second)."""
        now = time.perf_counter()
        recent = self._wall > now - STATS_WINDOW_S
        n = int(recent.sum())
        rate = n / STATS_WINDOW_S
        arms = self.arms
        selected = self.selected
        mine = selected.stats(recent)
        ticks = self._tick_time[recent] * 1e6
        return LoopStats(
            rate_hz=rate,
            realtime_factor=rate * selected.session.dt,
            step_median_us=mine.step_median_us,
            step_p99_us=mine.step_p99_us,
            ticks=self._count,
            dropped_ticks=self._dropped,
            telemetry_dropped=self.telemetry.dropped,
            fallbacks=sum(arm.fallbacks for arm in arms),
            resets=sum(arm.resets for arm in arms),
            errors=sum(arm.errors for arm in arms),
            paused=self._paused.is_set(),
            tick_median_us=float(np.median(ticks)) if n else float("nan"),
            tick_p99_us=float(np.percentile(ticks, 99)) if n else float("nan"),
            arms=tuple(mine if arm is selected else arm.stats(recent) for arm in arms),
        )  # fmt: skip

    # -- the thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        self.priority_raised = _raise_priority(self.priority_boost)
        due = time.perf_counter()
        while not self._stop.is_set():
            dt = self.arms[0].session.dt
            if self._paused.is_set():
                if self._step_once.is_set():
                    self._step_once.clear()
                    self._tick(time.perf_counter())
                self._stop.wait(0.02)
                due = time.perf_counter()
                continue
            self._step_once.clear()
            now = time.perf_counter()
            if now < due:
                # Yield (releasing the GIL) rather than sleep: a real sleep lets the virtual CPU idle, and the
                # next tick then runs ~3× slower (cold caches; measured 390 vs 140 µs median at 1 kHz).
                time.sleep(0.0 if due - now < SPIN_BELOW_S else min(due - now - SPIN_BELOW_S, 0.005))
                continue
            behind = now - due
            if behind > dt and self.telemetry.nbytes > BACKPRESSURE_BYTES:
                now = self._wait_for_telemetry(now)
                behind = now - due
            if behind > self.max_lag_s:
                self._dropped += int(behind / dt)
                due = now
            if self._tick(now):
                due = time.perf_counter()  # a mode switch: the new arms start on time, nothing counts as dropped
            due += dt

    def _wait_for_telemetry(self, since: float) -> float:
        """Behind schedule anyway (four arms on a slow host), give the telemetry thread up to `TELEMETRY_WAIT_S`
        to drain the queue rather than drop the recording's samples; the time then. On schedule the loop
        never waits, and a stalled telemetry thread costs it at most this wait per tick."""
        deadline = since + TELEMETRY_WAIT_S
        while self.telemetry.nbytes > BACKPRESSURE_BYTES and not self._stop.is_set():
            if (now := time.perf_counter()) > deadline:
                return now
            time.sleep(0.001)
        return time.perf_counter()

    def _tick(self, now: float) -> bool:
        """One loop tick: every arm steps once; True if a mode switch happened first."""
        switched = self._pending_arms is not None
        if switched:
            self._take_pending_arms()
        i = self._count % _RING
        for arm in self.arms:
            self._tick_arm(arm, i)
        self._wall[i] = now
        self._tick_time[i] = time.perf_counter() - now
        self._count += 1
        self.clock += self.arms[0].session.dt
        return switched

    def _tick_arm(self, arm: Arm, i: int) -> None:
        session = arm.session
        try:
            tick = session.tick()
        except Exception as err:  # a bug in a controller must not kill the page: reset and say so (once)
            session.reset()
            arm.errors += 1
            arm.step[i] = np.nan
            message = f"{session.controller_name}: control step failed ({type(err).__name__}: {err}); arm reset to q₀"
            if message != arm.last_error:
                arm.last_error = message
                self.notify(message, "ERROR")
            return
        arm.step[i] = tick.step_time_s
        arm.fallbacks += tick.command.fallback
        arm.saturated_ticks += tick.saturated
        self.telemetry.put(Sample(self.clock, tick, session.params.epsilon, arm.label))
        if tick.diverged:
            session.reset()
            arm.resets += 1
            self.notify(f"{tick.command.controller} diverged at t = {tick.t:.3f} s "
                        f"({tick.divergence}, μ = {tick.command.mu:.2g}); arm reset to q₀", "WARN")  # fmt: skip
            return
        arm.latest = tick


def item_bytes(item: Sample | Event) -> int:
    """What a queued sample or event costs in memory, bytes (a sample ≈ 6.3 KB for the Gen3)."""
    if type(item) is Sample:
        return SAMPLE_OBJECT_BYTES + item.tick.terms.packed.nbytes
    return EVENT_OBJECT_BYTES + len(item.text)


def _raise_priority(levels: int) -> bool:
    """Lower this thread's nice value by `levels` (Linux, needs CAP_SYS_NICE); False if not allowed.

    A browser on the same machine (Chromium raises its own compositor threads' priority as root) would
    otherwise take the control thread's CPU time. Where the kernel groups CPU time by session (autogroup), the
    nice value orders the thread only against its own session's threads, not a browser started in another
    (docs/speed.md, December 19).
    """
    if levels <= 0 or not hasattr(os, "setpriority"):
        return False
    tid = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) - levels)
    except OSError:
        return False
    return True
