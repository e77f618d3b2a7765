"""The controller interface: one method, `step(terms, reference, u_nom, params) -> Command` (and `tick`, the loop's
observer, reference input, step and reference integration in one).

A controller decides the joint torque τ and the input u_r fed to the reference system, given the model at
this tick and the observer's estimate of the external joint torque (`observer.py`). Everything the
loop, the UI and telemetry need is in the immutable `Command` it returns; they never look inside a
controller. Subclasses implement `_control`, which returns the torque, the joint acceleration it produces
under the model, u_r, V and V̇ and, for QP controllers, the solver outcome; `step` adds the diagnostics and
turns a failed QP or a non-finite torque into the documented fallback.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from typing import ClassVar, NamedTuple

import numpy as np

from .observer import MomentumObserver
from .params import Params
from .passivity import TaskError, task_error
from .qp import QpSolution
from .reference import Goal, ReferenceState, reference_input
from .robot import Terms


class Command(NamedTuple):
    """What one controller step decided, and why. Torques N·m, V in J, V̇ in W, times in s."""

    controller: str
    tau: np.ndarray  # (nv,) joint torque
    u_r: np.ndarray  # (6,) input to the reference system, [m/s²; rad/s²]
    qdd: np.ndarray  # (nv,) joint acceleration τ produces under the model
    fallback: bool  # τ is the fallback torque: the QP failed or the law gave a non-finite τ
    qp_status: str  # piqp's status ("solved", "max_iter_reached", ...), or "none" for closed-form laws
    V: float  # storage function
    Vdot: float  # its model-predicted derivative at this τ and u_r
    mu: float  # manipulability
    h: float  # barrier value μ − ε
    cbf_active: bool  # the ECBF row binds at the solution
    passivity_active: bool  # the V̇ ≤ 0 row binds at the solution
    build_time_s: float  # from the step's start to the QP solve: task error, rows, QP data (0 without QP); where the
    # compiled projection decides the step, build and projection are one call, counted here
    solve_time_s: float  # QP input check + piqp setup + solve (0 for closed-form laws and where the projection decided)
    relaxed: bool = False  # a barrier was relaxed on this step (capped demand, dropped rows or the recovery law)
    joints_active: bool = False  # a joint-range ECBF row binds at the solution
    speed_active: bool = False  # a joint-speed CBF row binds at the solution


class Decision(NamedTuple):
    """What `_control` returns. `qp` is None for closed-form controllers."""

    tau: np.ndarray
    qdd: np.ndarray
    u_r: np.ndarray
    qp: QpSolution | None
    V: float
    Vdot: float  # V̇ at this q̈ and u_r
    tau_finite: bool  # every entry of τ is finite (else `step` falls back)
    cbf_active: bool = False
    passivity_active: bool = False
    relaxed: bool = False  # see Command.relaxed
    joints_active: bool = False
    speed_active: bool = False


class Controller(ABC):
    """Task-space torque controller for the arm tracking the reference system."""

    name: ClassVar[str]
    learns_payload: ClassVar[bool] = False  # the model takes on an estimated payload while this controller runs

    def step(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
             tau_ext: np.ndarray | None = None) -> Command:  # fmt: skip
        """Decide τ and u_r at this tick; `tau_ext` is the estimated external joint torque (N·m, None: zero).
        Never raises on a solver failure: it falls back (see `fallback`)."""
        start = time.perf_counter()
        tau_ext = _ZERO[terms.v.shape[0]] if tau_ext is None else tau_ext
        return self._command(start, terms, reference, params, self._control(terms, reference, u_nom, params, tau_ext))

    def tick(self, terms: Terms, reference: ReferenceState, goal: Goal, params: Params, observer: MomentumObserver,
             tau_applied: np.ndarray, dt: float) -> tuple[Command, np.ndarray, ReferenceState]:  # fmt: skip
        """The loop's part of one control period: update the observer with the torque applied over the last one,
        take the reference's input toward the goal, `step`, and integrate the reference over dt with the u_r
        decided. Returns the command, τ̂_ext and the reference for the next tick. The QP controllers do all of
        it in one compiled call (`TaskQP.tick`), with the same result."""
        tau_ext = observer.update(terms, tau_applied, dt, params.observer_gain)
        command = self.step(terms, reference, reference_input(reference, goal, params), params, tau_ext)
        return command, tau_ext, reference.integrate(command.u_r, dt)

    def _command(self, start: float, terms: Terms, reference: ReferenceState, params: Params,
                 decision: Decision) -> Command:  # fmt: skip
        """The Command of a step that started at `start` (perf_counter) and decided `decision`: the documented
        fallback where the QP failed or τ is not finite, and the diagnostics."""
        qp = decision.qp
        use_fallback = (qp is not None and not qp.solved) or not decision.tau_finite
        if use_fallback:
            decision = fallback(terms, reference, params, qp)
        d = decision
        return self._diagnosed(terms, params, d.tau, d.u_r, d.qdd, use_fallback, qp.status if qp is not None else "none",
                               d.V, d.Vdot, d.cbf_active, d.passivity_active,
                               qp.started_at - start if qp is not None else 0.0,
                               qp.solve_time_s if qp is not None else 0.0, d.relaxed, d.joints_active,
                               d.speed_active)  # fmt: skip

    def _diagnosed(self, terms: Terms, params: Params, tau: np.ndarray, u_r: np.ndarray, qdd: np.ndarray,
                   fallback: bool, qp_status: str, V: float, Vdot: float, cbf_active: bool, passivity_active: bool,
                   build_time_s: float, solve_time_s: float, relaxed: bool, joints_active: bool,
                   speed_active: bool) -> Command:  # fmt: skip
        """The Command with its manipulability and barrier value (the one place a step's Command is built)."""
        mu = terms.mu
        # Positional, in Command's field order (on this path keywords cost ~1 µs more).
        return Command(self.name, tau, u_r, qdd, fallback, qp_status, V, Vdot, mu, mu - params.epsilon, cbf_active,
                       passivity_active, build_time_s, solve_time_s, relaxed, joints_active, speed_active)  # fmt: skip

    def reset(self) -> None:
        """Forget any state kept from earlier ticks (the arm was reset or this controller takes over)."""

    @abstractmethod
    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """τ, the q̈ it produces under the model, u_r, V and V̇, and the QP outcome if any."""


_ZERO = {n: np.zeros(n) for n in range(1, 64)}  # read-only zero external torques, by nv


def decided(err: TaskError, tau: np.ndarray, qdd: np.ndarray, u_r: np.ndarray, qp: QpSolution | None = None,
            cbf_active: bool = False) -> Decision:  # fmt: skip
    """A Decision whose V and V̇ come from the tick's task error."""
    return Decision(tau=tau, qdd=qdd, u_r=u_r, qp=qp, V=err.V, Vdot=float(err.vdot(qdd, u_r)),
                    tau_finite=math.isfinite(tau.dot(tau)), cbf_active=cbf_active)  # fmt: skip


def fallback(terms: Terms, reference: ReferenceState, params: Params, qp: QpSolution | None) -> Decision:
    """Safe command when a QP fails or a law gives a non-finite torque.

    τ = C v + g − M (k v): gravity and Coriolis compensation with inertia-scaled joint damping, so under
    the model q̈ = −k v (k = `d_fallback`, 1/s). Damping as a plain torque −d v would be unstable at 1 kHz:
    explicit integration needs dt·d·λmax(M⁻¹) < 2, and the wrist's inertia is ~6e-4 kg·m². The reference
    brakes (u_r = −K_D^ref ξ_r), which stays finite whatever the goal. No task-space guarantee holds on such
    a step; the Command reports `fallback=True` and a run counts it.
    """
    qdd = -params.d_fallback * terms.v
    return decided(task_error(terms, reference, params), inverse_dynamics(terms, qdd), qdd,
                   -params.kd_ref * reference.xi, qp)  # fmt: skip


def unsolved(terms: Terms, qp: QpSolution) -> Decision:
    """What a QP controller returns when its solve failed; `Controller.step` replaces it by `fallback`."""
    nan = np.full_like(terms.v, np.nan)
    return Decision(tau=nan, qdd=nan, u_r=np.full(6, np.nan), qp=qp, V=math.nan, Vdot=math.nan, tau_finite=False)


def inverse_dynamics(terms: Terms, qdd: np.ndarray) -> np.ndarray:
    """τ = M q̈ + C v + g."""
    return terms.M @ qdd + terms.nle


def forward_dynamics(terms: Terms, tau: np.ndarray) -> np.ndarray:
    """q̈ = M⁻¹ (τ − C v − g)."""
    return terms.Minv @ (tau - terms.nle)
