"""The two QP controllers (paper eqs. 11 and 13) as one least-squares problem built from terms.

Decision x = q̈ (standard) or x = (q̈, u_r) (proposed). Objective, two blocks of rows of ‖A x + b‖²:

    w₂ ‖q̈ − q̈₉(u_r)‖²_{M + I_a}     the correction to eq. 9's acceleration q̈₉(u_r) = J̄ u_r − c (u_r = u_nom: standard)
    ‖u_r − u_nom‖²_U                proposed only, U = w₁ I + σ w₂ Λ̃ (m/s², rad/s²; the task floor, below)

with c = M⁻¹ Jᵀ r₀ + N_a M⁻¹ (C + D_null) v (r₀ the task residual at q̈ = 0, u_r = 0; N_a = I − J̄ J), so that
q̈₉ has eq. 9's task acceleration and its null-space damping.

Equivalence with eq. 9. Both blocks vanish at (q̈₉(u_nom), u_nom): whenever eq. 9 satisfies the rows, the QP
returns it exactly, whatever the metric. A regulariser over all joints, w_q ‖q̈ + K_q v‖², instead traded against
the task and moved τ by ~9 % with every row slack.

The metric: Gauss's least constraint. Task and null-space parts are M-orthogonal,
‖Δq̈‖²_M = ‖J Δq̈‖²_Λ + ‖N_a Δq̈‖²_M = ‖Δτ‖²_{M⁻¹}: the first block is the task residual in the task inertia's
metric, rᵀ Λ⁻¹ r, plus the null-space motion in the joint inertia's, and a correction a row forces costs the
same per unit of inertia in every direction. Why exactly M. A binding row a·q̈_plant ≥ b predicts the plant's
acceleration as q̈ + M⁻¹τ̂, with τ̂ from the last period; a payload makes the plant heavier than the model
(M_p = M + ΔM, ΔM ⪰ 0), so it answers a change of command Δτ with M_p⁻¹Δτ, not M⁻¹Δτ, and the observer
reports the difference one period later. With the metric M the QP moves the active rows' q̈ along M⁻¹Gᵀ, and
that error loop's matrix is I − (G M_p⁻¹ Gᵀ)(G M⁻¹ Gᵀ)⁻¹, whose eigenvalues lie in [0, 1) for any payload:
the mismatch dies out. Any other metric W breaks that (G (M⁻¹ − M_p⁻¹) M W⁻¹ Gᵀ (G W⁻¹ Gᵀ)⁻¹ can exceed 1).
Measured: with I_a = 0.01 kg·m² added to M's wrist diagonal (M₇₇ ≈ 6e-4 kg·m²), a 120 N drag on an arm
carrying 2.5 kg sent 3 of 30 runs past 20 rad/s (131 rad/s, 5.8e3 N·m: a joint-speed row predicted +205
rad/s² for joint 5 while the plant did −1750) and one 4 kg run to 23 rad/s; with M, 200/200 and 0/200 (docs/guarantees.md).
The alternatives measured worse too:
- ‖r‖² in N and N·m weighs angular errors by the angular Λ, ~4 orders of magnitude below the linear one; where
  a row bound, the QP bought it with wrist accelerations of ~1000 rad/s² alternating from tick to tick (V rose
  8e-4 J per step on `paper` while its model V̇ stayed ≤ 0). ‖Λ⁻¹ r‖² (m/s², rad/s²) made the wrist as dear as
  the shoulder and blew up under a 60 N push at the barrier.
- The null-space part in rad/s² with weight 10⁻³ made self-motion nearly free: where the manipulability row and
  the V̇ row bound together (w₁ = 10³ on `paper`, a push at the barrier) the QP met them with null-space
  accelerations of 10³ rad/s², and the null-space kinetic energy, which V does not contain, went from 0.002 to
  6 J in 40 ms before the arm blew up.
`metric_armature` (I_a, kg·m² on every joint's diagonal, default 0) remains as a knob for such studies.

The task floor. On the minimisers of the first block (q̈ = q̈₉(u_r), where V̇ = −x̃̇ᵀK_D'x̃̇ holds by itself) the arm's
task acceleration follows u_r, so the paper's w₁ ‖u_r − u_nom‖² is all that its departure from eq. 9 costs: in
m/s² and rad/s², without inertia, while the null-space motion costs w₂ in M. With w₁ ≪ w₂ λ(Λ) a binding row was
therefore met by accelerating the whole arm through the task space: at the page's corner w₁ = 0.01, w₂ = 1000 a
150 N drag on 4 kg bound a joint-range row, u_r went to 10²–10³ m/s², τ alternated by ±10² N·m from tick to tick,
and the run diverged (of the 160 corner runs under that drag and load, seed 5151: 22 missed, 9 diverged, to 641
rad/s). The floor σ w₂ ‖Δu_r‖²_Λ̃ charges that departure at least a share σ (`task_floor`, 0.03) of the arm's own
correction per unit of task inertia (for w₁ → 0 the task part of the metric tends to σ/(1 + σ) w₂ Λ, Gauss's
again); it vanishes at u_nom (eq. 9 where the rows are slack is kept) and leaves the rows, and so feasibility,
alone. Those 160 runs: 6 misses, 0 divergences, joints ≤ 23.7 rad/s. Λ̃ = (Λ⁻¹ + I/λ̄)⁻¹ ⪯ λ̄ I caps the inertia
at λ̄ = FLOOR_INERTIA: Λ grows without bound toward a singularity (to 10³ kg at ε = 0.005), and uncapped the
floor pinned the reference along the singular direction, the V̇ row bound on every tick and the sampled loop
created up to 1.5e-2 J on undisturbed corner runs (σ = 0.01; main 1.9e-3, capped 1.75e-3). σ = 0.1 uncapped
removed as many of the drag's misses but more than doubled the default plant's ledger misses (46 → 120 of 200
runs above 10 µJ; capped at σ = 0.03: 50).

Rows, each a term returning (G, h) that the builder stacks (`barrier.py`; q̈_plant = q̈ + M⁻¹τ̂ with τ̂ the
observer's estimate of the external torque, demands capped at what the motors deliver):

    manipulability ECBF            J_μ q̈_plant ≥ b_μ
    joint-range ECBFs              on joints with a finite range
    joint-speed CBFs               v_i q̈_plant,i ≤ ½ γ (v_max² − v_i²) on every joint
    torque box (optional)          |M q̈ + C v + g| ≤ τ_max
    passivity (proposed only)      V̇(q̈, u_r) ≤ 0 in the model, divided by ‖x̃̇‖ and dropped below a tiny ‖x̃̇‖
    reference speeds (proposed)    v_r·u_lin ≤ ½ γ (s_v² − |v_r|²), ω_r·u_ang ≤ ½ γ (s_ω² − |ω_r|²) (reference.py)
    the hold (proposed, as cuts)   V̇ at the period's mean relative velocity ≤ 0 (`hold_value`), after the solve
    the period's share (proposed)  u_r toward u* where the period would create energy (`period_share`), last

The hold. V̇ ≤ 0 at the sample leaves V free to rise over the period the decision is held, by ½ dt² x̃̈ᵀ(Λx̃̈ + f)
to second order. Where a barrier row and the V̇ row bound together at small x̃̇ (a joint at its range against an
unreachable goal), the decision reversed x̃̇ every period (x̃̈ ≈ −2x̃̇/dt, mostly Λ-orthogonal to x̃̇, which the V̇
row cannot see) and V rose 1.2e-4 J in 3 s with V̇ = 0 at every sample. The hold row's cuts bring that to 6e-6 J.

The period's share. V − S changes over a held period at V̇_model = x̃̇ᵀw, w = Λx̃̈ + f, while x̃̇ moves at the
plant's acceleration, the model's plus â = J M⁻¹τ̂: the period creates dt g, g = (x̃̇ + ½ dt (x̃̈ + â))ᵀ w. The hold's
cuts take the model's acceleration and, being tangents, gain slowly where g is large; the two-stage fallback has
none. Under a push or a drag beyond the motors the V̇ row met the reference's speed rows far away (the reference
outside its limits, the rows nearly opposed) or had to follow a commanded acceleration the push cancelled, and
u_r jumped by 10³–10⁵ m/s² or rad/s² for one tick: V rose by up to 63 J that no port supplied, with V̇ ≤ 0 at every
sample (docs/guarantees.md, a reference jump's period). Last in every step where an external torque is estimated
(beyond the residual's floor) or the rows conflict, and where g > 0, u_r moves toward u* = J q̈ + J̇ v + Λ⁻¹f, where
w = 0, by the share s that makes g zero: along the segment w = (1 − s) w(u_r), so g(s) = (1 − s)(g − s b) with
b = ½ dt dᵀΛd, s = min(1, g / b), in closed form (`period_share`). q̈ and τ stay as decided, V̇ becomes (1 − s) V̇
and keeps its sign, and the reference may leave its speed limits for that tick: where the two meet only far away,
the period's energy comes first. Elsewhere the plant's acceleration is the model's and the hold's cuts answer;
applied there too, the share moved most runs a little and lost 4 of 200 within-motor 60 N pushes (docs/guarantees.md).

The reference's speed limits as rows. The standard QP's reference runs on u_nom, which is projected onto them;
the proposed QP's u_r is free, and where rows bind it follows the arm (the objective's first block is cheapest
with J̄ u_r at the constrained q̈). Under a push on an arm carrying a payload the model lacks, that drove the
reference to 19 m/s and 1.3 m from the tool, whose spring then asked for 10⁴ N·m (60 N push + 4 kg: 206
rad/s; the standard QP held the same case at 4.7 rad/s). With the limits as rows the reference cannot outrun
them; V̇ ≤ 0 is then met with q̈ where u_r would have to (the arm brakes a push faster than the reference).

The V̇ row stays on the model: the plant's V̇ is V̇_model + x̃̇ᵀ J̄ᵀ τ_ext, so V̇_model ≤ 0 is passivity with
respect to the external port, V(t) − V(t₀) ≤ ∫ x̃̇ᵀ J̄ᵀ τ_ext dt, which is what the passivity ledger checks with
the true τ_ext (not the estimate). Shifting it by the estimate would make the arm resist every push instead.

Feasibility (paper Prop. 2, extended). The V̇ row is always satisfiable through u_r, whose coefficient −Λx̃̇ is
non-zero whenever x̃̇ is, also within the reference's speed rows: with the reference within its limits each
holds at u_r = 0 and leaves a half-space, so only −Λx̃̇ = (α v_r, β ω_r) with α, β ≥ 0 exactly leaves u_r no
room (q̈ still has). Each barrier row alone is feasible (its demand is capped at the motors' reach). Rows
can conflict with one another, chiefly against the torque box when a push is stronger than the motors. Then
the step is solved once more with every row but the torque box softened (`QpSolver.solve_soft`): exact where
the rows can all hold, otherwise the least costly violation, priced joint speeds > reference speeds > V̇ > μ >
joint ranges (PENALTY_*), always feasible, and continuous in the data. The proposed QP does it in two stages,
the arm's acceleration from the physical rows as the standard QP decides it, then u_r for V̇ ≤ 0 and the
reference's speeds at that acceleration (`TaskQP._conflicted`). Dropping rows in turn instead (as
before) switched the active set from tick to tick under a push beyond the motors' strength and left the joints
at 10² rad/s; the joint-speed rows went first, which is the wrong way round. Such steps count as relaxed. Rows
that nearly depend on one another can also all hold and meet only far away, where holding them takes any
torque: without the torque rows nothing bounds it (1.07e4 N·m for one tick at the far slider corner). Their
multipliers then exceed their prices, and since the soft solve keeps exactly every row whose multiplier is below
its price (an exact penalty), without the torque rows the soft solve is taken wherever it differs from the hard
one (`qp.priced_out`). With them the box bounds the hard answer, which stands (the soft one gave up range rows
the box could still meet, and joints ran faster after it). Where the
manipulability barrier is degenerate — μ < ε with a gradient too small to climb at bounded torque (∇μ
vanishes at q = 0) — no barrier-based law can leave; the steps then follow a joint-space posture law toward
a well-conditioned posture (`recovery_step`), relaxed, until μ ≥ ε, where the barrier takes over.

Sampling. The residual uses the sampled damping K_D' of `sampling.py` (equal to K_D unless the control rate is
too low for K_D at this state), and c the sampled null-space damping D' (equal to N_a M⁻¹ D_null unless a
self-motion mode is too light for the rate: the wrist held straight), so that the QP controllers stay stable at
rates where eq. 9 diverges (the paper ran at ~300 Hz; eq. 9 needs ≳ 400 Hz at q₀).
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from .barrier import degenerate as degenerate_barrier
from .barrier import joint_range_barrier, joint_speed_barrier, manipulability_barrier, torque_box
from .base import Command, Controller, Decision, forward_dynamics, inverse_dynamics, unsolved
from .energy_account import RESIDUAL_FLOOR, EnergyAccount, settle
from .jit import kernel
from .linalg import a_bt, cholesky, dot, forward_solve, mat_mat, mat_vec, spd_inverse
from .observer import MomentumObserver, filter_gain, observe
from .params import Params
from .passivity import passivity_row, task_error, task_error_kernel
from .qp import PROJECTION_TOL, QpSolution, QpSolver, Whitened, priced_out, projected, whiten
from .reference import Goal, ReferenceState, integrate_kernel, nominal_input, reference_input_kernel
from .robot import Terms
from .sampling import sampled_damping, sampled_null_damping

# The task floor's inertia cap λ̄ (kg, kg·m²; "The task floor" above): Λ grows without bound toward a singularity.
FLOOR_INERTIA = 2.0
ACTIVE_MULTIPLIER = 1e-8  # a row whose (whitened) multiplier exceeds this binds at the solution
# The hold row (`hold_value`): at most this many cuts a tick, until the hold's mean V̇ is at most HOLD_TOL (W; 3e-8 J
# over a 3 s run, against the 1e-5 J that the ledger's criterion allows an undisturbed one).
HOLD_CUTS, HOLD_TOL = 4, 1e-8
_GAINS = ("kp_lin", "k_R", "kd_lin", "kd_ang", "w1", "w2", "task_floor", "metric_armature", "d_null", "epsilon",
          "alpha1", "alpha2", "joint_margin", "vdot_row_min_speed", "max_joint_speed", "joint_speed_gain",
          "ref_max_speed", "ref_max_rate", "ref_speed_gain")  # `_problem`'s order  # fmt: skip
# Where the rows conflict, each may be violated at this cost per unit (of its whitened, unit-normal row) in the
# fallback solve (`QpSolver.solve_soft`): the joint speeds dearest, then V̇ ≤ 0, the manipulability barrier and
# last the joint ranges (MuJoCo's range limits back them physically). 0: never violated (the boxes).
PENALTY_SPEED, PENALTY_REF, PENALTY_VDOT, PENALTY_MU, PENALTY_RANGE = 1e8, 3e7, 1e7, 1e6, 1e5


class TaskQP(Controller):
    """Shared step of `StandardQP` and `Proposed`: one compiled call (`_decide`) on the common tick; where it
    leaves the tick to Python, two compiled calls around piqp's solve (and its soft fallback)."""

    reference_input: ClassVar[bool]  # u_r is a decision variable (proposed) or fixed to u_nom (standard)
    learns_payload: ClassVar[bool] = True  # the session's model takes on the payload it estimates (payload.py)

    def __init__(self, joint_lower: np.ndarray, joint_upper: np.ndarray, recovery_posture: np.ndarray,
                 control_period: float, actuator_limits: np.ndarray | None = None, torque_rows: bool = False,
                 solver: QpSolver | None = None) -> None:  # fmt: skip
        self.nv = nv = len(recovery_posture)
        self.solver = solver or QpSolver()
        # The motors' torque limits (N·m): the barriers' demands are capped at what they can deliver; None: unlimited.
        self.actuator_limits = np.full(nv, np.inf) if actuator_limits is None else np.array(actuator_limits, float)
        if torque_rows and not np.isfinite(self.actuator_limits).all():
            raise ValueError("torque rows need finite actuator limits")
        self.torque_rows = torque_rows  # |τ_i| ≤ actuator_limits_i as QP rows (the paper's Assumption 1 has none)
        self.control_period = float(control_period)  # s, for the sampled damping (sampling.py)
        self.lower = np.array(joint_lower, dtype=float)
        self.upper = np.array(joint_upper, dtype=float)
        self.recovery_posture = np.array(recovery_posture, dtype=float)
        self._params: Params | None = None
        self._config = np.empty(0)  # `_tick`'s: the gains, the reference's, the ranges, the caps, the limits, dt
        self._gains = np.empty(len(_GAINS))
        self._cap = np.empty(nv)  # barrier_torque_share × actuator_limits, set with the gains
        # Rows at most (the ECBF, both ends of every range, the speeds, the torque box, the reference's speeds,
        # V̇ ≤ 0): `_decide` writes their multipliers after q̈, u_r and τ in one buffer.
        self._max_rows = 1 + 2 * nv + nv + 2 * nv + 2 + 1
        self.account = EnergyAccount()  # the proposed QP's (`energy_account.py`); the standard QP leaves it unused
        self.reset()

    def reset(self) -> None:
        """Forget the arm's history: the recovery law's state and the energy account (which restarts at the next V)."""
        self.recovering = False  # on the recovery posture law (see `recovery_step`), until μ ≥ ε
        self.account.restart()

    def _gains_for(self, params: Params) -> np.ndarray:
        """The parameters named in `_GAINS` as one array, rebuilt only when the parameters change (with the torque
        caps and `_tick`'s configuration)."""
        if params is not self._params:
            self._params, self._gains = params, np.array([getattr(params, name) for name in _GAINS])
            self._cap = params.barrier_torque_share * self.actuator_limits
            reference = [params.kp_ref, params.kd_ref, params.ref_max_speed, params.ref_max_rate, params.ref_speed_gain]
            self._config = np.concatenate((self._gains, reference, self.lower, self.upper, self._cap,
                                           self.actuator_limits, [self.control_period]))  # fmt: skip
        return self._gains

    def problem(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                tau_ext: np.ndarray) -> tuple:  # fmt: skip
        """The QP (`Whitened`), each row's violation penalty for the fallback solve, V, V̇ as an affine function of x
        ((n + 1,): coefficients, constant; over q̈ and u_r for both controllers), the hold row's data
        (f = e + ΛQJ̄x̃̇, (6,), zeros for the standard QP; `hold_value`), the row layout (index of the V̇ row or −1,
        end of the joint-range rows), whether any barrier demand was capped, and whether the manipulability barrier
        is degenerate."""
        return _problem(*self._problem_args(terms, reference, u_nom, params, tau_ext))

    def _problem_args(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                      tau_ext: np.ndarray, reference_input: bool | None = None) -> tuple:  # fmt: skip
        """`_problem`'s arguments; `reference_input` False: the standard QP's problem (u_r at u_nom)."""
        r = reference
        with_input = self.reference_input if reference_input is None else reference_input
        return (terms.packed, terms.layout.dtype, r.R, r.p, r.xi, u_nom, self._gains_for(params), self.lower,
                self.upper, self.control_period, with_input, tau_ext, self._cap, self.actuator_limits,
                self.torque_rows)  # fmt: skip

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        if not self.recovering:  # the common tick: build, projection and unpacking in one compiled call
            nv = terms.v.shape[0]
            out = np.empty(2 * nv + 6 + self._max_rows)
            decided, V, Vdot, tau_finite, cbf, passive, joints, speeds, capped, m = _decide(
                *self._problem_args(terms, reference, u_nom, params, tau_ext), PROJECTION_TOL, ACTIVE_MULTIPLIER, out
            )
            if decided:
                n = nv + 6 if self.reference_input else nv
                # Build and projection were one call: its time counts as the build's, and the solve (piqp's) took none.
                qp = QpSolution(out[:n], "solved", True, 0.0, out[2 * nv + 6 : 2 * nv + 6 + m], time.perf_counter())
                return Decision(out[nv + 6 : 2 * nv + 6], out[:nv], out[nv : nv + 6], qp, V, Vdot, tau_finite, cbf,
                                passive, capped, joints, speeds)  # fmt: skip
        return self._control_slow(terms, reference, u_nom, params, tau_ext)

    def tick(self, terms: Terms, reference: ReferenceState, goal: Goal, params: Params, observer: MomentumObserver,
             tau_applied: np.ndarray, dt: float) -> tuple[Command, np.ndarray, ReferenceState]:  # fmt: skip
        """`Controller.tick` in one compiled call (`_tick`: the observer's update, the reference input, `_decide` and
        the reference's integration) on the common tick, with the same result; the rest as `Controller.tick`."""
        if self.recovering:
            command, tau_ext, following = super().tick(terms, reference, goal, params, observer, tau_applied, dt)
            return command, tau_ext, self._settled(terms, reference, command.V, observer.residual, dt, following)
        start = time.perf_counter()
        nv = self.nv  # (terms.v would make a view, ~1 µs inside a tick)
        out = np.empty(2 * nv + 6 + self._max_rows + _TICK_TAIL + nv)
        r = reference
        self._gains_for(params)
        decided, V, Vdot, tau_finite, cbf, passive, joints, speeds, capped, m = _tick(
            terms.packed, terms.layout.dtype, r.R, r.p, r.xi, goal.R, goal.p, self._config, self.reference_input,
            self.torque_rows, observer.previous, observer.filter.state, tau_applied, dt,
            filter_gain(params.observer_gain, dt), observer.started, self.account.state, out,
        )  # fmt: skip
        tail = out.shape[0] - _TICK_TAIL - nv
        tau_ext = observer.updated(out[tail : tail + nv])
        if decided and tau_finite:  # the common tick: the Command straight from the buffer
            command = self._diagnosed(terms, params, out[nv + 6 : 2 * nv + 6], out[nv : nv + 6], out[:nv], False,
                                      "solved", V, Vdot, cbf, passive, time.perf_counter() - start, 0.0, capped,
                                      joints, speeds)  # fmt: skip
            return command, tau_ext, ReferenceState(out[-18:-9].reshape(3, 3), out[-9:-6], out[-6:])
        if decided:  # τ is not finite: `_command` falls back, and the fallback's u_r drives the reference
            n = nv + 6 if self.reference_input else nv
            qp = QpSolution(out[:n], "solved", True, 0.0, out[2 * nv + 6 : 2 * nv + 6 + m], time.perf_counter())
            decision = Decision(out[nv + 6 : 2 * nv + 6], out[:nv], out[nv : nv + 6], qp, V, Vdot, tau_finite, cbf,
                                passive, capped, joints, speeds)  # fmt: skip
        else:
            decision = self._control_slow(terms, reference, out[tail + nv : tail + nv + 6], params, tau_ext)
        command = self._command(start, terms, reference, params, decision)
        return command, tau_ext, self._settled(terms, reference, command.V, observer.residual, dt,
                                               reference.integrate(command.u_r, dt))  # fmt: skip

    def _settled(self, terms: Terms, reference: ReferenceState, V: float, residual: np.ndarray, dt: float,
                 following: ReferenceState) -> ReferenceState:  # fmt: skip
        """`following`, the reference integrated from this tick's, drawn by the proposed controller's energy account
        (`energy_account.py`; the standard QP's reference runs on u_nom alone)."""
        if self.reference_input:
            self.account.settle(terms, reference, V, residual, dt, following)
        return following

    def _control_slow(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                      tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """The tick `_decide` leaves to Python: a degenerate barrier (the recovery law), a problem the projection
        declines (piqp, then its soft fallback) or one that is not finite."""
        qp_data, penalties, V, vdot, hold, rows, capped, degenerate = self.problem(terms, reference, u_nom, params,
                                                                                   tau_ext)  # fmt: skip
        # Recover from a degenerate start until μ ≥ ε (handing back earlier, where Λ is still huge along the
        # lost directions, makes eq. 9's forces explode).
        self.recovering = (self.recovering or degenerate) and terms.mu < params.epsilon
        if self.recovering:
            return recovery_step(terms, reference, params, self.recovery_posture,
                                 self.actuator_limits if self.torque_rows else None, self.reference_input)  # fmt: skip
        relaxed = capped
        qp = self.solver.solve_least_squares(qp_data)
        far = qp.solved and not self.torque_rows and priced_out(qp.duals, penalties)  # rows that meet far away
        conflicted = qp.status in ("primal_infeasible", "max_iter_reached") or far
        if conflicted:
            # The rows conflict (the motors' box cannot meet them all): the least costly violation, by priority
            # (PENALTY_*), feasible whenever the torque box is (always: it bounds q̈ alone); with a reference
            # input, the arm's part first (`_conflicted`).
            if self.reference_input:
                qp = self._conflicted(terms, reference, u_nom, params, tau_ext, vdot, rows, qp_data.h.shape[0])
            else:
                qp = self.solver.solve_soft(qp_data, penalties)
            relaxed = True
        if not qp.solved:
            return unsolved(terms, qp)
        passive_hold = False
        if self.reference_input and not relaxed:
            qp, passive_hold = self._held(qp, qp_data, terms, vdot, hold)
        if self.reference_input:
            x = qp.x.copy()
            if period_share(terms.packed, terms.layout.dtype, reference.xi, hold, vdot, tau_ext, self.control_period,
                            conflicted, x):  # fmt: skip
                qp, passive_hold = qp._replace(x=x), True
        qdd, u_r, tau, Vdot, tau_finite, cbf_active, passivity_active, joints_active, speed_active = _unpack(
            qp.x, qp.duals, terms.packed, terms.layout.dtype, u_nom, vdot, rows, ACTIVE_MULTIPLIER,
            self.actuator_limits, self.torque_rows
        )
        return Decision(tau, qdd, u_r, qp, V, Vdot, tau_finite, cbf_active, passivity_active or passive_hold, relaxed,
                        joints_active, speed_active)  # fmt: skip

    def _conflicted(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                    tau_ext: np.ndarray, vdot: np.ndarray, rows: tuple, m: int) -> QpSolution:  # fmt: skip
        """The proposed QP where its rows conflict, in two stages. First the arm's acceleration from the physical
        rows alone, as the standard QP decides it (u_r held at u_nom: the same rows, prices and objective); then
        the reference's input nearest u_nom that keeps V̇ ≤ 0 at that acceleration within the reference's speed
        rows (soft as well, the speeds dearer). One soft solve over (q̈, u_r) priced the rows in a metric that u_r's
        block shapes, and under a push beyond the motors gave up other joints' speed rows than the standard QP
        does, at twice its collapses of μ (docs/guarantees.md, what still breaks 1). The x and duals returned
        are laid out as the one-stage problem's (`m` rows, `rows` as `problem` gives them)."""
        arm, penalties = _problem(*self._problem_args(terms, reference, u_nom, params, tau_ext, False))[:2]
        first = self.solver.solve_soft(arm, penalties)
        if not first.solved:
            return first
        nv = self.nv
        qdd = first.x
        G, h = reference_speed_rows(reference.xi, params.ref_max_speed, params.ref_max_rate, params.ref_speed_gain, 0)
        prices = [PENALTY_REF, PENALTY_REF]
        if rows[0] >= 0:  # the V̇ row: a_q·q̈ + a_u·u_r + b ≤ 0, with q̈ decided
            G = np.vstack((G, vdot[nv : nv + 6]))
            h = np.append(h, -(dot(vdot[:nv], qdd) + vdot[nv + 6]))
            prices.append(PENALTY_VDOT)
        second = self.solver.solve_soft(whiten(np.eye(6), -u_nom, G, h, np.ones(h.shape[0], dtype=np.bool_)),
                                        np.array(prices))  # fmt: skip
        u_r = second.x if second.solved else u_nom
        duals = np.zeros(m)
        duals[: first.duals.shape[0]] = first.duals  # the arm's rows lead the one-stage layout, in its order
        if second.solved:
            duals[first.duals.shape[0] : first.duals.shape[0] + 2] = second.duals[:2]
            if rows[0] >= 0:
                duals[rows[0]] = second.duals[2]
        return first._replace(x=np.concatenate((qdd, u_r)), duals=duals,
                              solve_time_s=first.solve_time_s + second.solve_time_s)  # fmt: skip

    def _held(self, qp: QpSolution, w: Whitened, terms: Terms, vdot: np.ndarray,
              hold: np.ndarray) -> tuple[QpSolution, bool]:  # fmt: skip
        """`_decide`'s hold cuts on a solution piqp found: each cut joins the rows and the problem is solved again
        (`hold_value`, `hold_cut`). A cut that leaves the rows without a solution is dropped with the rest (the
        solution before it stands). Returns the solution and whether a cut binds."""
        binds = False
        for _ in range(HOLD_CUTS):
            g, grad = hold_value(terms.packed, terms.layout.dtype, hold, vdot, self.control_period, qp.x)
            if not g > HOLD_TOL:
                break
            row, bound, violated = hold_cut(w.L, w.x0, qp.x, g, grad)
            cut = w._replace(G=np.vstack((w.G, row[None, :])), h=np.append(w.h, bound),
                             violated=np.append(w.violated, violated), working=np.append(w.working, True))  # fmt: skip
            solution = self.solver.solve_least_squares(cut)
            if not solution.solved:
                break
            w, binds = cut, binds or solution.duals[-1] > ACTIVE_MULTIPLIER
            qp = solution._replace(duals=solution.duals[: qp.duals.shape[0]])
        return qp, binds


def recovery_step(terms: Terms, reference: ReferenceState, params: Params, posture: np.ndarray,
                  tau_max: np.ndarray | None = None, passive: bool = False) -> Decision:  # fmt: skip
    """Leave a degenerate singularity: q̈ = −k_p (q − q_rec) − k_d v toward a well-conditioned posture (well
    posed for any J), while the reference is drawn onto the tool, u_r = −K (X_r ⊖ X) − D (ξ_r − ξ) with the
    same gains, so that V is small when the QP takes over. A relaxed step: no barrier holds on it.
    With `tau_max` (the torque rows on) τ is clipped to the motors' box and q̈ is the model's answer to it: a
    push beyond the motors that left μ degenerate otherwise made this law ask for 1.5e3 N·m.
    `passive` (the proposed controller, whose u_r is its own): u_r is moved the least onto V̇ ≤ 0 at this q̈,
    which its coefficient −Λx̃̇ allows whenever x̃̇ ≠ 0 (paper Prop. 2); the law alone let V̇ reach 6e3 W on the
    ticks after a 60 N push beyond the wrist's motors drove μ to 0.004 ε."""
    kp, kd = params.recovery_kp, params.recovery_kd
    qdd = -kp * (terms.q - posture) - kd * terms.v
    u_r = nominal_input(reference, Goal(R=terms.R, p=terms.p), kp, kd) + kd * terms.xi
    err = task_error(terms, reference, params)
    tau = inverse_dynamics(terms, qdd)
    if tau_max is not None:
        tau = np.clip(tau, -tau_max, tau_max)
        qdd = forward_dynamics(terms, tau)
    excess, a_ur = err.vdot(qdd, u_r), err.vdot.a_ur
    reach = a_ur.dot(a_ur)  # zero where x̃̇ lies in the null space of a singular Λ (its pseudo-inverse)
    if passive and excess > 0.0 and reach > 0.0 and np.linalg.norm(err.xdot) > params.vdot_row_min_speed:
        u_r = u_r - (excess / reach) * a_ur
    return Decision(tau=tau, qdd=qdd, u_r=u_r, qp=None, V=err.V, Vdot=float(err.vdot(qdd, u_r)),
                    tau_finite=bool(np.isfinite(tau).all()), relaxed=True)  # fmt: skip


@kernel
def _problem(packed, layout, ref_R, ref_p, ref_xi, u_nom, gains, lower, upper, dt, reference_input, tau_ext,  # noqa: ANN001, ANN202
             tau_cap, tau_max, torque_rows):  # noqa: ANN001, ANN202
    """`TaskQP.problem` from the `Terms` buffer, the reference, the parameters named in `_GAINS`, the estimated
    external torque, the barriers' torque caps and the motors' limits (for the torque rows)."""
    (kp, k_R, kd_lin, kd_ang, w1, w2, floor, armature, d_null, epsilon, alpha1, alpha2, joint_margin, min_speed,
     max_speed, g_speed, ref_speed, ref_rate, g_ref) = gains  # fmt: skip
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    xdot, e, V, a_qdd, a_ur, b_vdot, _, r0 = task_error_kernel(
        packed, layout, ref_R, ref_p, ref_xi, kp, k_R, kd_lin, kd_ang
    )
    n = nv + 6 if reference_input else nv
    K_D, _ = sampled_damping(packed, layout, kd_lin, kd_ang, dt)
    for i in range(6):  # r0 with K_D' x̃̇ in place of K_D x̃̇ (equal unless the rate is too low for K_D)
        r0[i] += dot(K_D[i], xdot) - (kd_lin if i < 3 else kd_ang) * xdot[i]
    # Objective rows: √w₂ Lᵀ (q̈ − J̄ u_r + c) (nv) with L Lᵀ = M + I_a, and √w₁ (u_r − u_nom) (6, proposed), where
    # q̈₉(u_r) = J̄ u_r − c is eq. 9's acceleration: c = M⁻¹ Jᵀ r0 + N_a M⁻¹ C v + D' v, D' = N_a M⁻¹ D_null
    # unless a self-motion mode is too fast for the rate (sampling.py).
    P = t.N_Minv
    c = mat_vec(a_bt(t.Minv, t.J), r0) + mat_vec(P, mat_vec(t.C, t.v)) + mat_vec(sampled_null_damping(P, d_null, dt), t.v)
    H = t.M.copy()
    for i in range(nv):
        H[i, i] += armature
    L, _ = cholesky(H)
    W = np.sqrt(w2) * np.ascontiguousarray(L.T)
    k = nv + (6 if reference_input else 0)
    A = np.zeros((k, n))
    b = np.empty(k)
    A[:nv, :nv] = W
    if reference_input:
        A[:nv, nv:] = -mat_mat(W, t.Jbar)
        b[:nv] = mat_vec(W, c)
        damped = t.Lambda_inv.copy()  # Λ̃⁻¹ = Λ⁻¹ + I / λ̄: the task inertia, at most λ̄ in any direction
        for i in range(6):
            damped[i, i] += 1.0 / FLOOR_INERTIA
        U = floor * w2 * spd_inverse(damped)[0]  # the second block's metric w₁ I + σ w₂ Λ̃, factored below
        for i in range(6):
            U[i, i] += w1
        S = np.ascontiguousarray(cholesky(U)[0].T)
        A[nv:, nv:] = S
        b[nv:] = -mat_vec(S, u_nom)
    else:
        b[:nv] = mat_vec(W, c - mat_vec(t.Jbar, u_nom))
    # Rows, in this order: the manipulability ECBF, the joint-range ECBFs, the joint-speed CBFs, the torque box and
    # the scaled V̇ ≤ 0; each block a (G, h) term.
    G_mu, h_mu, capped, _ = manipulability_barrier(packed, layout, epsilon, alpha1, alpha2, tau_ext, tau_cap)
    degenerate = degenerate_barrier(packed, layout, epsilon, alpha1, tau_cap)
    no_q, no_u = (np.zeros((0, nv)), np.zeros(0)), (np.zeros((0, n)), np.zeros(0))
    G_q, h_q, capped_q = joint_range_barrier(packed, layout, lower, upper, joint_margin, alpha1, alpha2, tau_ext,
                                             tau_cap)  # fmt: skip
    G_n, h_n, capped_n = joint_speed_barrier(packed, layout, max_speed, g_speed, tau_ext, tau_cap)
    G_t, h_t = torque_box(packed, layout, tau_max) if torque_rows else no_q
    G_v, h_v = passivity_row(xdot, a_qdd, a_ur, b_vdot, min_speed) if reference_input else no_u
    G_r, h_r = reference_speed_rows(ref_xi, ref_speed, ref_rate, g_ref, nv) if reference_input else no_u
    blocks = ((G_mu, h_mu), (G_q, h_q), (G_n, h_n), (G_t, h_t))
    m = G_v.shape[0] + G_r.shape[0]
    for block in blocks:
        m += block[1].shape[0]
    G = np.zeros((m, n))
    h = np.empty(m)
    penalties = np.zeros(m)
    r = 0
    for (Gb, hb), penalty in zip(blocks, (PENALTY_MU, PENALTY_RANGE, PENALTY_SPEED, 0.0)):
        G[r : r + hb.shape[0], :nv] = Gb
        h[r : r + hb.shape[0]] = hb
        penalties[r : r + hb.shape[0]] = penalty
        r += hb.shape[0]
    for i in range(G_r.shape[0]):
        G[r + i] = G_r[i]
        h[r + i] = h_r[i]
        penalties[r + i] = PENALTY_REF
    with_vdot = G_v.shape[0] > 0
    if with_vdot:
        G[m - 1] = G_v[0]
        h[m - 1] = h_v[0]
        penalties[m - 1] = PENALTY_VDOT
    m_q = 1 + G_q.shape[0]
    m_speed = m_q + G_n.shape[0]
    vdot = np.empty(nv + 7)  # V̇ over (q̈, u_r), then its constant
    vdot[:nv] = a_qdd
    vdot[nv : nv + 6] = a_ur
    vdot[nv + 6] = b_vdot
    hold = np.zeros(6)  # f = e + Λ Q J̄ x̃̇, for the hold row (`hold_value`; proposed only)
    if reference_input:
        hold[:] = e + mat_vec(t.Lambda, mat_vec(t.Q, mat_vec(t.Jbar, xdot)))
    always = np.zeros(m, dtype=np.bool_)  # the manipulability and V̇ rows bind together on most barrier ticks
    always[0] = True
    if with_vdot:
        always[m - 1] = True
    rows = (m - 1 if with_vdot else -1, m_q, m_speed)  # the V̇ row's index (or −1), the ends of the range and speed rows
    return whiten(A, b, G, h, always), penalties, V, vdot, hold, rows, capped or capped_q or capped_n, degenerate


@kernel
def _decide(packed, layout, ref_R, ref_p, ref_xi, u_nom, gains, lower, upper, dt, reference_input, tau_ext,  # noqa: ANN001, ANN202
            tau_cap, tau_max, torque_rows, tol, active, out):  # noqa: ANN001, ANN202
    """The common tick of `TaskQP._control` in one call (each call from Python costs ~1 µs, and each array it
    returns another ~0.5): `_problem`, the projection (`qp.projected`) and `_unpack`, with q̈, u_r, τ and the rows'
    multipliers written into `out`. Returns (decided, V, V̇, τ finite, the ECBF, V̇, joint-range and joint-speed rows
    binding, relaxed, number of rows); decided is False, and nothing is written, where the barrier is degenerate,
    the data are not finite or the projection cannot certify its answer: Python then takes the step
    (`TaskQP._control_slow`)."""
    w, penalties, V, vdot, hold, rows, capped, degenerate = _problem(packed, layout, ref_R, ref_p, ref_xi, u_nom,
                                                                     gains, lower, upper, dt, reference_input,
                                                                     tau_ext, tau_cap, tau_max, torque_rows)  # fmt: skip
    m = w.h.shape[0]
    nv = packed.view(layout)[0].v.shape[0]
    if degenerate or not w.finite or out.shape[0] < 2 * nv + 6 + m:
        return False, V, 0.0, False, False, False, False, False, capped, m
    ok, x, duals = projected(w.L, w.x0, w.violated, w.G, w.h, w.c, tol)
    if not ok or (not torque_rows and priced_out(duals, penalties)):
        return False, V, 0.0, False, False, False, False, False, capped, m
    binds = False  # a hold cut binds
    if reference_input:
        G, h, violated = w.G, w.h, w.violated
        for _ in range(HOLD_CUTS):
            g, grad = hold_value(packed, layout, hold, vdot, dt, x)
            if not g > HOLD_TOL:
                break
            row, bound, x0_violates = hold_cut(w.L, w.x0, x, g, grad)
            k = h.shape[0]
            G_cut, h_cut, violated_cut = np.empty((k + 1, x.shape[0])), np.empty(k + 1), np.empty(k + 1, np.bool_)
            G_cut[:k], h_cut[:k], violated_cut[:k] = G, h, violated
            G_cut[k], h_cut[k], violated_cut[k] = row, bound, x0_violates
            ok, x, all_duals = projected(w.L, w.x0, violated_cut, G_cut, h_cut, w.c, tol)
            if not ok:
                return False, V, 0.0, False, False, False, False, False, capped, m
            G, h, violated, duals, binds = G_cut, h_cut, violated_cut, all_duals[:m], binds or all_duals[k] > active
        binds = period_share(packed, layout, ref_xi, hold, vdot, tau_ext, dt, False, x) or binds
    qdd, u_r, tau, Vdot, tau_finite, cbf, passive, joints, speeds = _unpack(x, duals, packed, layout, u_nom, vdot,
                                                                            rows, active, tau_max, torque_rows)  # fmt: skip
    passive = passive or binds
    out[:nv] = qdd
    out[nv : nv + 6] = u_r
    out[nv + 6 : 2 * nv + 6] = tau
    out[2 * nv + 6 : 2 * nv + 6 + m] = duals
    return True, V, Vdot, tau_finite, cbf, passive, joints, speeds, capped, m


_N_GAINS = len(_GAINS)
_TICK_TAIL = 6 + 9 + 3 + 6  # `_tick` writes u_nom, then the next reference's R, p and ξ, after τ̂_ext at out's end


@kernel
def _tick(packed, layout, ref_R, ref_p, ref_xi, goal_R, goal_p, config, reference_input, torque_rows, previous,  # noqa: ANN001, ANN202
          observer_state, tau_applied, tick_dt, observer_k, started, account, out):  # noqa: ANN001, ANN202
    """`TaskQP.tick` in one call: the observer's update (`observer.observe`, in place on its state), the reference
    input (`reference_input_kernel`), `_decide` and, where it decided, the reference integrated over `tick_dt`
    with its u_r and, for the proposed QP, drawn by its energy account (`energy_account.settle`, on `account`).
    `config` is `TaskQP._config` (one argument instead of eight: each costs its unboxing). Writes τ̂_ext, u_nom and
    the next reference's R, p, ξ at the end of `out` (`_TICK_TAIL`, after `_decide`'s part) and returns `_decide`'s
    figures; nothing of the reference where it did not decide."""
    nv = tau_applied.shape[0]
    g = _N_GAINS
    gains, o = config[:g], g + 5
    lower, upper = config[o : o + nv], config[o + nv : o + 2 * nv]
    tau_cap, tau_max = config[o + 2 * nv : o + 3 * nv], config[o + 3 * nv : o + 4 * nv]
    tail = out.shape[0] - _TICK_TAIL - nv
    tau_ext = observe(packed, layout, previous, tau_applied, observer_state, tick_dt, observer_k, started)
    kp, kd, max_speed, max_rate, gain = config[g], config[g + 1], config[g + 2], config[g + 3], config[g + 4]
    u_nom = reference_input_kernel(ref_R, ref_p, ref_xi, goal_R, goal_p, kp, kd, max_speed, max_rate, gain)
    out[tail : tail + nv] = tau_ext
    out[tail + nv : tail + nv + 6] = u_nom
    figures = _decide(packed, layout, ref_R, ref_p, ref_xi, u_nom, gains, lower, upper, config[o + 4 * nv],
                      reference_input, tau_ext, tau_cap, tau_max, torque_rows, PROJECTION_TOL, ACTIVE_MULTIPLIER,
                      out)  # fmt: skip
    if figures[0]:
        R, p, xi = integrate_kernel(ref_R, ref_p, ref_xi, out[nv : nv + 6], tick_dt)
        if reference_input and figures[3]:  # τ is finite: this reference is the next one (else Python falls back)
            settle(packed, layout, ref_R, ref_p, ref_xi, figures[1], observer_state[2], tick_dt, account, R, p, xi)
        for i in range(3):
            for j in range(3):
                out[tail + nv + 6 + 3 * i + j] = R[i, j]
        out[tail + nv + 15 : tail + nv + 18] = p
        out[tail + nv + 18 : tail + nv + 24] = xi
    return figures


@kernel
def hold_value(packed, layout, f, vdot, dt, x):  # noqa: ANN001, ANN201
    """The hold row at a decision x = (q̈, u_r), f from `_problem`: V̇ at the period's mean relative velocity and its
    gradient,

        g(x) = (x̃̇ + ½ dt x̃̈)ᵀ (Λ x̃̈ + f) = V̇(x) + ½ dt x̃̈ᵀ (Λ x̃̈ + f),   x̃̈ = J q̈ + J̇ v − u_r,  f = e + Λ Q J̄ x̃̇,

    V's change over one held period divided by dt, to second order (the sample's V̇ is its first). g is convex
    (Λ ≻ 0), so g ≤ 0 is a ball in x̃̈, which a linear row cannot state; its tangent at x (Kelley's cut,
    `hold_cut`), ∇g(x)·(x' − x) ≤ −g(x), holds wherever g ≤ 0 does, so the cut never makes the problem
    infeasible. Evaluated every tick; the cut is built only where g exceeds HOLD_TOL."""
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    n = x.shape[0]
    xdd = mat_vec(t.J, x[:nv]) + t.Jdot_v - x[nv:]
    Lambda_xdd = mat_vec(t.Lambda, xdd)
    g = dot(vdot[:n], x) + vdot[n] + 0.5 * dt * dot(xdd, Lambda_xdd + f)
    w = 0.5 * dt * (2.0 * Lambda_xdd + f)  # ½ dt (2 Λ x̃̈ + f): the second-order part's gradient in x̃̈
    grad = vdot[:n].copy()
    grad[:nv] += mat_vec(t.J.T, w)
    grad[nv:] -= w
    return g, grad


@kernel
def period_share(packed, layout, ref_xi, f, vdot, tau_ext, dt, conflicted, x):  # noqa: ANN001, ANN201
    """The period's share ("The period's share" above): where the held period would create energy, u_r (x[nv:], in
    place) moved toward u* = J q̈ + J̇ v + Λ⁻¹ f by the share that makes it zero; True if it moved. Acts where an
    external torque is estimated beyond the residual's floor (energy_account.py) or the rows `conflicted`; elsewhere
    the plant's acceleration is the model's, whose period the hold's cuts answer.

    V − S changes over the period by ∫ x̃̇ᵀ w dt, w = Λ x̃̈ + f (V̇'s gradient, held), with x̃̇ moving at the plant's
    acceleration x̃̈ + â, â = J M⁻¹ τ̂ (τ̂ beyond the floor): g = (x̃̇ + ½ dt (x̃̈ + â))ᵀ w. Along u(s) = u_r + s d,
    d = u* − u_r, w = (1 − s) Λ d, so g(s) = (1 − s)(g − s b), b = ½ dt dᵀΛd: zero at s = g / b (or 1); V̇ becomes
    (1 − s) V̇(u_r), its sign kept."""
    size = np.sqrt(dot(tau_ext, tau_ext))
    if not (conflicted or size > RESIDUAL_FLOOR):
        return False
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    xdd = mat_vec(t.J, x[:nv]) + t.Jdot_v
    d = xdd + mat_vec(t.Lambda_inv, f) - x[nv:]
    w = mat_vec(t.Lambda, d)
    a = np.zeros(6)
    if size > RESIDUAL_FLOOR:
        a = mat_vec(t.J, mat_vec(t.Minv, (1.0 - RESIDUAL_FLOOR / size) * tau_ext))
    g = dot(t.xi - ref_xi + 0.5 * dt * (xdd - x[nv:] + a), w)
    b = 0.5 * dt * dot(d, w)
    if not (g > HOLD_TOL and b > 0.0):
        return False
    n = x.shape[0]
    before = dot(vdot[:n], x) + vdot[n]
    x[nv:] += min(1.0, g / b) * d
    a_u = vdot[nv:n]  # V̇ is exactly (1 − s) V̇(u_r) but for round-off in Λ Λ⁻¹ (large near a singular posture):
    excess = dot(vdot[:n], x) + vdot[n] - max(before, 0.0)  # taken out along V̇'s gradient in u_r
    if excess > 0.0 and dot(a_u, a_u) > 0.0:
        x[nv:] -= (excess / dot(a_u, a_u)) * a_u
    return True


@kernel
def hold_cut(L, x0, x, g, grad):  # noqa: ANN001, ANN201
    """The tangent of the hold row at x (g and ∇g from `hold_value`) as a whitened unit row and bound, as `whiten`
    makes the others, and whether the unconstrained minimiser x0 violates it."""
    n = x.shape[0]
    bound = dot(grad, x) - g
    x0_violates = dot(grad, x0) > bound + 1e-12 * (1.0 + abs(bound))
    column = np.empty((n, 1))
    column[:, 0] = grad
    row = forward_solve(L, column)[:, 0]  # (G L⁻ᵀ)ᵀ = L⁻¹ Gᵀ, as `whiten`
    norm = np.sqrt(dot(row, row))
    if norm > 0.0:
        row /= norm
        bound /= norm
    return row, bound, x0_violates


@kernel
def reference_speed_rows(xi, max_speed, max_rate, gain, nv):  # noqa: ANN001, ANN201
    """The reference's speed limits (reference.py) as rows over x = (q̈, u_r): v_r·u_lin ≤ ½ γ (s_v² − |v_r|²) and
    ω_r·u_ang ≤ ½ γ (s_ω² − |ω_r|²)."""
    G = np.zeros((2, nv + 6))
    h = np.empty(2)
    for k, (start, limit) in enumerate(((0, max_speed), (3, max_rate))):
        w = xi[start : start + 3]
        G[k, nv + start : nv + start + 3] = w
        h[k] = 0.5 * gain * (limit * limit - dot(w, w))
    return G, h


@kernel
def _unpack(x, duals, packed, layout, u_nom, vdot, rows, active, tau_max, torque_rows):  # noqa: ANN001, ANN202
    """q̈, u_r (u_nom when it is not a variable), τ = M q̈ + C v + g, V̇ at the solution, whether τ is finite, and
    whether the manipulability row, the V̇ row, any joint-range row and any joint-speed row bind (multiplier above
    `active`). With the torque rows τ is clipped to their box: the solvers meet it to their tolerance (4e-8 N·m
    over on one tick of 3,600 runs within the Gen3's motors), which the plant would clip and count as saturated."""
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    qdd = x[:nv].copy()
    u_r = x[nv:].copy() if x.shape[0] > nv else u_nom.copy()
    tau = mat_vec(t.M, qdd) + t.nle
    if torque_rows:
        np.clip(tau, -tau_max, tau_max, tau)
    Vdot = dot(vdot[:nv], qdd) + dot(vdot[nv : nv + 6], u_r) + vdot[nv + 6]
    vdot_row, joints_end, speed_end = rows
    joints = speeds = False
    for j in range(1, joints_end):
        joints = joints or duals[j] > active
    for j in range(joints_end, speed_end):
        speeds = speeds or duals[j] > active
    return (qdd, u_r, tau, Vdot, np.isfinite(tau).all(), duals[0] > active,
            vdot_row >= 0 and duals[vdot_row] > active, joints, speeds)  # fmt: skip
