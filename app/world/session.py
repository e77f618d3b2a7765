"""The closed loop. One tick: read state → model terms → controller → apply τ → step plant → integrate
the reference.

Other threads (the UI) never touch the loop's state directly: they `request` a controller, parameters, a
goal, a push, a mouse-spring grab, plant options (applied at the next reset), a ledger restart or a reset,
and the loop applies the latest request at the start of its next tick. Each tick also keeps the passivity
ledger (`ledger.py`), restarted on reset and on a controller switch.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from controllers import (
    Command,
    Goal,
    MomentumObserver,
    Params,
    ReferenceState,
    RobotModel,
    Terms,
    check_controller,
    make_controller,
)  # fmt: skip
from controllers.base import Controller
from controllers.linalg import dot
from controllers.observer import tool_force
from controllers.payload import PayloadEstimate, carried_payload
from controllers.sampling import sampling_margin

from .drag import Spring
from .ledger import PassivityLedger
from .plant import TORQUE_LIMIT_SETS, PlantError, PlantOptions
from .robots import Scenario, load_robot
from .sim import Sim

MAX_JOINT_SPEED = 50.0  # ‖v‖, rad/s: beyond this, with no disturbance acting lately, a run has blown up (DESIGN §6)
MAX_TRANSIENT_SPEED = 1000.0  # ‖v‖, rad/s: beyond this a run has blown up whatever acts on it
DISTURBANCE_GRACE_S = 1.0  # after a push ends, MAX_JOINT_SPEED applies again only this much later, s
MAX_TORQUE = 1e5  # ‖τ‖, N·m
MAX_PUSH_FORCE = 1000.0  # ‖F‖ of a requested push, N (the page offers far less)
MAX_PUSH_DURATION = 10.0  # s
MAX_CONTROL_RATE = 100_000.0  # Hz
MAX_SUBSTEPS = 10_000  # plant steps per control period
RELEASE = "release"  # `request(drag=RELEASE)` lets go of the mouse spring


def plant_substeps(control_rate: float, sim_dt: float) -> int:
    """Plant steps per control period for a control rate (Hz) and a largest plant step (s); ValueError if the
    pair is not one a session runs (non-positive, too fast, or too many plant steps per tick)."""
    if not (math.isfinite(control_rate) and control_rate > 0):
        raise ValueError(f"control rate must be a positive number of Hz, got {control_rate!r}")
    if not (math.isfinite(sim_dt) and sim_dt > 0):
        raise ValueError(f"sim step must be a positive number of seconds, got {sim_dt!r}")
    if control_rate > MAX_CONTROL_RATE:
        raise ValueError(f"control rate must be at most {MAX_CONTROL_RATE:g} Hz, got {control_rate!r}")
    dt = 1.0 / control_rate
    substeps = max(1, round(dt / sim_dt))
    if substeps > MAX_SUBSTEPS:
        raise ValueError(f"a control period of {dt:g} s is over {MAX_SUBSTEPS} plant steps of {sim_dt:g} s")
    return substeps


class Tick(NamedTuple):
    """One control period. State, reference and command are those at the start of the tick."""

    t: float  # simulated time at the start of the tick, s
    terms: Terms  # the model at the tick's state
    reference: ReferenceState
    goal: Goal
    command: Command
    diverged: bool  # the torque or the state after the tick is non-finite or absurd (`divergence` says which)
    terms_time_s: float  # wall time of RobotModel.terms
    step_time_s: float  # wall time of terms + `Controller.tick` (the observer's update, the reference input, the step
    # and the reference's integration)
    joint_limit: bool = False  # MuJoCo enforced a joint range during the tick (a force the model omits)
    disturbed: bool = False  # an external force acted on the arm within DISTURBANCE_GRACE_S before the tick's end
    instability: str | None = None  # MuJoCo's own instability warning during the tick (it then resets the state)
    divergence: str | None = None  # why the tick counts as diverged: "torque", "joint speed", "non-finite state", "mujoco: …"
    supplied_energy: float = 0.0  # passivity ledger at the tick's start: S, J
    passivity_margin: float = 0.0  # L = V − V(t₀) − S, J
    saturated: bool = False  # a plant torque limit clipped τ during the tick
    tau_ext_estimate: np.ndarray | None = None  # (nv,) the observer's τ̂_ext at the tick's start, N·m (controllers/observer.py)
    tau_applied: np.ndarray | None = None  # (nv,) the torque the motors delivered over the tick (τ within the plant's
    # limits), N·m; None if the plant was not stepped (a diverged torque)
    params: Params | None = None  # the parameters the tick ran with
    dt: float = math.nan  # its control period, s

    @property
    def sampling_margin(self) -> float:
        """2/dt over the fastest damping rate at the tick's state (`controllers.sampling`): < 1, eq. 9 is unstable
        at this rate. Computed when read: the page reads it a few times a second, not on every tick."""
        return math.inf if self.params is None else sampling_margin(self.terms, self.params, self.dt)

    @property
    def external_force_estimate(self) -> np.ndarray:
        """The estimated external force at the tool, J̄ᵀτ̂ (linear part, world frame, N): for τ_ext = Jᵀ F, exactly F."""
        if self.tau_ext_estimate is None:
            return np.zeros(3)
        return tool_force(self.terms, self.tau_ext_estimate)

    @property
    def q(self) -> np.ndarray:
        return self.terms.q

    @property
    def v(self) -> np.ndarray:
        return self.terms.v

    @property
    def tool_R(self) -> np.ndarray:
        return self.terms.R

    @property
    def tool_p(self) -> np.ndarray:
        return self.terms.p


def stacked(vectors: Sequence[np.ndarray]) -> np.ndarray:
    """Vectors of one length (one a tick, of one arm) as the rows of one array. One concatenate: for many small
    vectors half the cost of `np.stack` or `np.array`, which handle each element on its own (and check lengths,
    which the callers' ticks share by construction)."""
    return np.concatenate(vectors).reshape(len(vectors), -1)


def check_torque_limits(plant: PlantOptions, robot: str) -> None:
    """A robot's name as `torque_limits` names that robot's own motors: PlantError for another's."""
    limits = plant.torque_limits
    if limits not in (None, "motors") and limits != Path(robot).name:
        raise PlantError("torque_limits", f"{limits!r} names another robot's motors; this is {robot!r} (use 'motors')")


def motor_limits_option(robot: str) -> str:
    """The `torque_limits` value that clamps `robot`'s motors: its name when it ships under assets/, else "motors"."""
    name = Path(robot).name
    return name if name in TORQUE_LIMIT_SETS and Path(robot).name == robot else "motors"


def check_push(force: np.ndarray, duration: float) -> np.ndarray:
    """The push force as a (3,) float array; ValueError naming what is wrong with it."""
    f = np.asarray(force, dtype=float)
    if f.shape != (3,):
        raise ValueError(f"push force must be 3 numbers (N), got shape {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError(f"push force must be finite, got {f.tolist()}")
    if np.linalg.norm(f) > MAX_PUSH_FORCE:
        raise ValueError(f"push force must be at most {MAX_PUSH_FORCE:g} N, got {np.linalg.norm(f):.4g} N")
    if not (math.isfinite(duration) and 0.0 < duration <= MAX_PUSH_DURATION):
        raise ValueError(f"push duration must be in (0, {MAX_PUSH_DURATION:g}] s, got {duration!r}")
    return f.copy()


@dataclass
class _Requests:
    controller: str | None = None
    params: Params | None = None
    goal: Goal | None = None
    push: tuple[np.ndarray, float] | None = None
    drag: Spring | str | None = None  # a grab (or its new target), or RELEASE
    plant: PlantOptions | None = None
    restart_ledger: bool = False
    reset: bool = False


@dataclass
class Session:
    """The simulated arm under one of the controllers, tracking a reference toward a goal."""

    scenario: Scenario
    controller_name: str = "proposed"
    params: Params = field(default_factory=Params)
    control_rate: float = 1000.0  # Hz
    sim_dt: float = 0.001  # largest plant step, s; the plant takes a whole number of steps per tick
    integrator: str = "euler"  # how MuJoCo steps the plant: "euler" (semi-implicit) or "rk4" (sim.INTEGRATORS)
    goal: Goal | None = None  # None: the scenario's goal
    plant: PlantOptions = field(default_factory=PlantOptions)  # model error and torque limits, plant only
    qp_torque_limits: bool = False  # the QP controllers keep |τ| within the MJCF's motor limits (QP rows)

    def __post_init__(self) -> None:
        check_controller(self.controller_name)
        self.substeps = plant_substeps(self.control_rate, self.sim_dt)
        self.dt = 1.0 / self.control_rate
        self.description = load_robot(self.scenario.robot)  # the arm's folder under assets/ (robots.py)
        check_torque_limits(self.plant, self.description.name)
        self.robot = RobotModel.from_mjcf(self.description.mjcf, self.description.tool_site)
        self.sim = Sim(self.robot.joint_names, self.description.scene, timestep=self.dt / self.substeps,
                       tool_site=self.description.tool_site, plant=self.plant, integrator=self.integrator)  # fmt: skip
        self.ledger = PassivityLedger()
        self.observer = MomentumObserver(self.robot.nv)
        # What the QP controllers' model learns the arm carries.
        self.payload = PayloadEstimate(self.robot.nv, self.robot.model.gravity.linear)
        self._next_plant: PlantOptions | None = None
        self._dead_grab = -1  # a grab that a reset ended: its later target updates are ignored
        if self.goal is None:
            self.goal = Goal.from_rpy(self.scenario.goal_rpy, self.scenario.goal_position)
        self._controllers: dict[str, Controller] = {}
        self._lock = threading.Lock()
        self._requests = _Requests()
        self._pending = False  # set after a request is stored; lets a tick skip the lock when nothing is asked
        self.reset()
        self.controller(self.controller_name)

    def sibling(self, controller_name: str) -> Session:
        """A new session like this one (scenario, rates, parameters, goal, plant — a pending one included —
        and torque rows) under `controller_name`, at q₀: compare mode's other arms."""
        return Session(self.scenario, controller_name=controller_name, params=self.params,
                       control_rate=self.control_rate, sim_dt=self.sim_dt, integrator=self.integrator, goal=self.goal,
                       plant=self._next_plant or self.plant, qp_torque_limits=self.qp_torque_limits)  # fmt: skip

    # -- hand-over from other threads -------------------------------------------------------------

    def request(self, *, controller: str | None = None, params: Params | None = None, goal: Goal | None = None,
                push: np.ndarray | None = None, push_duration: float = 0.2, reset: bool = False,
                drag: Spring | str | None = None, plant: PlantOptions | None = None,
                restart_ledger: bool = False) -> None:  # fmt: skip
        """Ask for changes that take effect at the start of the next tick (thread-safe).

        `push` is a world-frame force (N) on the tool point, held for `push_duration` s of simulated time. Raises
        ValueError, naming the input, for a non-finite or absurd push (‖F‖ > MAX_PUSH_FORCE), a duration outside
        (0, MAX_PUSH_DURATION] s or an unknown controller (a goal validates itself: `Goal`).
        `drag` starts or moves the mouse spring (`Spring`) or lets it go (`RELEASE`); `plant` takes effect
        at the next reset; `restart_ledger` restarts the passivity ledger at the current state.
        """
        if controller is not None:
            check_controller(controller)
        if push is not None:
            push = check_push(push, push_duration)
        if plant is not None:
            check_torque_limits(plant, self.description.name)
        with self._lock:
            r = self._requests
            r.controller = controller or r.controller
            r.params = params or r.params
            r.goal = goal or r.goal
            if push is not None:
                r.push = (push, float(push_duration))
            r.reset = r.reset or reset
            r.drag = drag if drag is not None else r.drag
            r.plant = plant or r.plant
            r.restart_ledger = r.restart_ledger or restart_ledger
            self._pending = True

    def _apply_requests(self) -> None:
        if self._pending:
            with self._lock:
                r, self._requests, self._pending = self._requests, _Requests(), False
            self._apply(r)
        if self.sim.drag is not None:  # the mouse spring is a disturbance too: fast joints are excused meanwhile
            self.disturbed_until = max(self.disturbed_until, self.time + self.dt + DISTURBANCE_GRACE_S)
        if self.time >= self._push_ends_at:
            self.sim.set_push(np.zeros(3))
            self._push_ends_at = math.inf

    def _apply(self, r: _Requests) -> None:
        if r.controller is not None:
            if r.controller != self.controller_name:
                self.ledger.restart()
                self.controller(r.controller).reset()  # it takes over from here: nothing of its past applies
            self.controller_name = r.controller
        if r.params is not None:
            self.params = r.params
        if r.goal is not None:
            self.goal = r.goal
        if r.plant is not None:
            self._next_plant = r.plant
        if r.reset:
            self.reset()
        if r.restart_ledger:
            self.ledger.restart()
        if r.drag == RELEASE:
            self.sim.set_drag(None)
        elif r.drag is not None and r.drag.grab_id != self._dead_grab:
            self.sim.set_drag(r.drag)
        if r.push is not None:
            force, duration = r.push
            self.sim.set_push(force)
            self._push_ends_at = self.time + duration
            self.disturbed_until = max(self.disturbed_until, self._push_ends_at + DISTURBANCE_GRACE_S)

    # -- the loop ---------------------------------------------------------------------------------

    def reset(self) -> None:
        """Arm to q₀ at rest, reference at rest at the scenario's start pose; goal and controller kept.

        Plant options asked for since the last reset take effect; the drag is let go; the ledger restarts."""
        s = self.scenario
        if self.sim.drag is not None:
            self._dead_grab = self.sim.drag.grab_id
        if self._next_plant is not None:
            self.plant, self._next_plant = self._next_plant, None
            self.sim.set_plant(self.plant)
        self.sim.reset(s.q0)
        self._state: tuple[int, np.ndarray, np.ndarray] | None = None  # (sim.moves, q, v) at the last tick's end
        self.ledger.restart()
        self.observer.reset()
        self.payload.reset()
        self.robot.set_payload(0.0)
        self.most_payload_carried = 0.0  # the heaviest payload the model carried since the reset, kg
        for controller in self._controllers.values():
            controller.reset()
        if s.reference_position is None:
            pose = self.robot.tool_pose(s.q0)
            self.reference = ReferenceState.at_rest(pose.rotation, pose.translation)
        else:
            self.reference = ReferenceState.at_rest(Goal.from_rpy(s.reference_rpy, s.reference_position).R,
                                                    s.reference_position)  # fmt: skip
        self.time = 0.0
        self._push_ends_at = math.inf
        self.disturbed_until = -math.inf  # simulated time until which a disturbance excuses fast joints

    def controller(self, name: str) -> Controller:
        """The (cached) controller instance called `name`. A new one takes discarded ticks at the current state
        (`Controller.tick`: observer, reference input and integration included), so that loading compiled kernels
        does not land in the first timed tick."""
        if name not in self._controllers:
            robot, scratch = self.robot.model, MomentumObserver(self.robot.nv)  # the loop's observer is not touched
            controller = self._controllers[name] = make_controller(
                name, self.scenario.q0, joint_limits=(robot.lowerPositionLimit, robot.upperPositionLimit),
                recovery_posture=self.description.recovery_posture, control_period=self.dt,
                actuator_limits=self.sim.plant_config.torque_limits, torque_rows=self.qp_torque_limits,
            )
            q, v = self.sim.state()
            terms = self.robot.terms(q, v + 1e-3)  # moving, so every branch of the kernels is loaded
            for _ in range(2):  # the observer's first update only records the state; the second estimates
                controller.tick(terms, self.reference, self.goal, self.params, scratch, np.zeros(len(q)), self.dt)
            controller.reset()
        return self._controllers[name]

    def terms(self) -> Terms:
        q, v = self.sim.state()
        return self.robot.terms(q, v)

    def _learn_payload(self, controller: Controller, terms: Terms, q: np.ndarray, v: np.ndarray,
                       params: Params) -> None:  # fmt: skip
        """Update the payload estimate from this tick's residual and let the model carry its share (payload.py);
        where it changes, the observer and the energy account are rebased on the same state under the new model.
        A controller that does not learn runs on the MJCF alone."""
        carried = self.robot.payload
        if controller.learns_payload:
            estimate = self.payload.update(terms, self.observer.residual, carried, self.dt, params.payload_window,
                                           self.description.max_payload_kg)  # fmt: skip
            target = carried_payload(estimate, carried)
        else:
            self.payload.pause()
            target = 0.0
        if target == carried:
            return
        self.robot.set_payload(target)
        self.most_payload_carried = max(self.most_payload_carried, target)
        self.observer.rebase(self.robot.terms(q, v), self.payload.carried_torque(terms, target - carried))
        account = getattr(controller, "account", None)
        if account is not None:
            account.rebase(target - carried)

    def tick(self) -> Tick:
        """Run one control period and report it."""
        self._apply_requests()
        controller = self._controllers.get(self.controller_name) or self.controller(self.controller_name)
        sim, dt, ref, goal, params = self.sim, self.dt, self.reference, self.goal, self.params
        state = self._state
        q, v = state[1:] if state is not None and state[0] == sim.moves else sim.state()
        start = time.perf_counter()
        terms = self.robot.terms(q, v)
        terms_done = time.perf_counter()
        # The observer takes the torque applied over the last tick; the reference for the next one comes along.
        command, tau_ext, ref_next = controller.tick(terms, ref, goal, params, self.observer, sim.applied, dt)
        self._learn_payload(controller, terms, q, v, params)
        done = time.perf_counter()
        ledger = self.ledger.observe(command.V)
        tau = command.tau
        # Euclidean norms (compiled: numpy's dot costs ~1 µs a call); `not (x <= limit)` is also true for NaN, so one
        # comparison covers non-finite values.
        divergence = None if dot(tau, tau) <= MAX_TORQUE**2 else "torque"
        joint_limit, instability, saturated, applied = False, None, False, None
        disturbed = self.time + dt <= self.disturbed_until
        if divergence is None:
            saturated = sim.set_torque(tau)
            applied = sim.applied
            joint_limit = sim.step(self.substeps)
            instability = sim.instability()
            self.reference = ref_next
            self.ledger.supply(terms, ref.xi, self.reference.xi, sim.external, sim.timestep)
            q_next, v_next = sim.state()
            self._state = sim.moves, q_next, v_next
            xi_r = self.reference.xi
            speed_limit = MAX_TRANSIENT_SPEED if disturbed else MAX_JOINT_SPEED
            if instability is not None:
                divergence = f"mujoco: {instability}"
            elif not (math.isfinite(dot(q_next, q_next)) and math.isfinite(dot(xi_r, xi_r))):
                divergence = "non-finite state"
            elif not dot(v_next, v_next) <= speed_limit**2:
                divergence = "joint speed"
        # Positional, in Tick's field order (keywords cost ~1 µs more a tick).
        tick = Tick(self.time, terms, ref, goal, command, divergence is not None, terms_done - start, done - start,
                    joint_limit, disturbed, instability, divergence, ledger.supplied, ledger.margin, saturated, tau_ext,
                    applied, params, dt)  # fmt: skip
        self.time += dt
        return tick
