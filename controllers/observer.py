"""The external joint torque, estimated from τ, q and v alone: the generalised-momentum residual.

With p = M(q) v the plant obeys ṗ = τ + τ_ext + C(q, v)ᵀ v − g(q) (Ṁ = C + Cᵀ), so over one control period

    e_k = (p_k − p_{k−1}) / dt − (τ + Cᵀ v − g)_{k−1}

is τ_ext over that period, up to O(dt), with no acceleration and no M⁻¹ (De Luca and Mattone 2003; Haddadin,
De Luca and Albu-Schäffer, IEEE T-RO 2017). τ_ext here is everything the model does not explain: pushes, the
mouse spring, a payload's weight and inertia, friction, joint-limit impacts. The classic residual low-passes it,
r_k = r_{k−1} + K_O dt (e_k − r_{k−1}), which is first order: it lags a disturbance that changes at a constant
rate by rate/K_O for good.

Why second order. The barrier rows use the estimate to predict the plant's acceleration (barrier.py), and the
QP's next command depends on that prediction, so the lag sits inside a loop. Where the plant is heavier than
the model (a payload), the plant answers a command change with a fraction κ of what the model predicts, the
loop closes at K_O κ instead of K_O, and a slowly changing disturbance leaves a standing error: with 4 kg at the
tool the manipulability row's prediction was off by ~0.4 1/s² and μ settled 12 % below ε (an ECBF settles at
h = −error/α₁). So the residual is filtered by a critically damped α-β filter, an estimate r with its rate ρ,

    predict r⁻ = r + ρ dt;  ν = e_k − r⁻;  r = r⁻ + α ν;  ρ = ρ + (β / dt) ν,
    α = 1 − λ²,  β = (1 − λ)²,  λ = e^(−K_O dt),

whose two poles sit at λ, the continuous double pole at −K_O mapped exactly, at every rate. It follows ramps with
no standing error in closed loop too (two integrators), and `estimate` is its prediction for the coming period,
r + ρ dt. K_O = 0 switches the observer off (τ̂ = 0). On hardware the rate state amplifies velocity noise more
than the first-order residual does; in simulation the residual is exact to O(dt).

The gain. The same κ sets how fast the loop closes: with 4 kg at the tool a swing along the barrier changes the
payload's inertial torque faster than K_O κ follows (τ̂ on joint 2 from 49 to −13 N·m in 15 ms), the rows
predict from a stale estimate, and μ dipped below 0.98 ε after a released drag. K_O = 400 1/s (`Params`) nearly
halves that lag: 150 N drags on an arm carrying 2 or 4 kg, 400 runs on fresh seed 6464, recovered late in 3 at 200 and
in none at 400 (docs/guarantees.md). The map matters at that gain: Euler's λ = 1 − K_O dt, capped at dead-beat
(as before), is dead-beat from 400 Hz down, where the prediction triples a period-2 alternation (its gain at
z = −1 is 0.56, 1.78 and 3 at 1 − λ = 0.4, 0.8 and 1): a loaded, dragged arm at 250 Hz reached 49 rad/s. The
exact map gives 1 − λ = 0.33 at 1 kHz, 0.55 at 500 Hz, 0.70 at 333 Hz and 0.80 at 250 Hz, where K_O = 200 ran
at 0.60 and 0.80 before: the low rates keep what they held.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel
from .linalg import mat_vec
from .robot import Terms, TermsLayout


class DisturbanceFilter:
    """The α-β filter above for one vector signal, sampled once per control period."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.reset()

    def reset(self) -> None:
        # r, the filtered signal at the last sample, ρ, its rate per s, and the last sample itself (unfiltered)
        self.state = np.zeros((3, self.n))
        self.prediction = np.zeros(self.n)  # r + ρ dt: the estimate for the coming period

    def step(self, sample: np.ndarray, dt: float, gain: float) -> np.ndarray:
        """Take one sample (the signal over the period just ended) and return the prediction for the next one."""
        self.prediction = _filter_step(self.state, sample, dt, filter_gain(gain, dt))
        return self.prediction

    def steps_unmodelled(self, packed: np.ndarray, layout: TermsLayout, v_next: np.ndarray, tau: np.ndarray,
                         dt: np.ndarray, gain: np.ndarray) -> np.ndarray:  # fmt: skip
        """`step` over many periods in one call, each with the sample M (v_next − v)/dt + C v + g − τ: the torque
        the model does not explain over a period that went from a `Terms` state to v_next under τ (what an ideal
        observer would read). Row i of `packed` (k, layout.size) is period i's `Terms` buffer, of `v_next` and `tau`
        (k, nv) its end velocity and torque, of `dt` and `gain` (k,) its period and K_O; returns the (k, nv)
        predictions, each for the period after its row."""
        k = -np.expm1(-gain * dt)  # `filter_gain`, row by row
        predictions = _unmodelled_steps(packed, layout.dtype, v_next, tau, self.state, dt, k)
        if predictions.shape[0]:
            self.prediction = predictions[-1].copy()
        return predictions


class MomentumObserver:
    """τ̂_ext for one arm, updated once per control tick (N·m, model joint order)."""

    def __init__(self, nv: int) -> None:
        self.nv = nv
        self.filter = DisturbanceFilter(nv)
        self.reset()

    @property
    def estimate(self) -> np.ndarray:
        """τ̂_ext for the current tick."""
        return self.filter.prediction

    @property
    def residual(self) -> np.ndarray:
        """The last update's residual e_k, unfiltered: the mean external torque over the period just ended (to O(dt);
        zero before the second update). The energy account prices the period's supply with it (energy_account.py)."""
        return self.filter.state[2]

    def reset(self) -> None:
        """Start again at the next update (τ̂ = 0 there): after a reset of the arm or a jump of its state."""
        self.started = False  # an update has recorded p and Cᵀ v − g (the first one only records them)
        self.previous = np.zeros((2, self.nv))  # p and Cᵀ v − g at the previous tick
        self.filter.reset()

    def update(self, terms: Terms, tau_applied: np.ndarray, dt: float, gain: float) -> np.ndarray:
        """τ̂_ext at this tick, given the torque the motors applied since the previous update (N·m), the period
        dt (s) and K_O (1/s)."""
        return self.updated(observe(terms.packed, terms.layout.dtype, self.previous, tau_applied, self.filter.state,
                                     dt, filter_gain(gain, dt), self.started))  # fmt: skip

    def rebase(self, terms: Terms, carried: np.ndarray) -> None:
        """The model changed under the observer (it took on a payload): record this tick's p and Cᵀ v − g again from
        `terms`, the same state under the new model, and take `carried`, the external torque that the model now
        explains (N·m), off the estimate, its last sample and its prediction, so that neither the next residual nor
        τ̂ counts it twice."""
        if self.started:
            self.previous[0] = terms.M @ terms.v
            self.previous[1] = terms.C.T @ terms.v - terms.g
            self.filter.state[0] -= carried
            self.filter.state[2] -= carried
            self.filter.prediction = self.filter.prediction - carried

    def updated(self, prediction: np.ndarray) -> np.ndarray:
        """Record an update that `observe` made in place on `previous` and `filter.state` (compiled callers run it
        inside their own kernel: `task_qp`); returns τ̂_ext."""
        self.filter.prediction = prediction
        self.started = True
        return prediction


def filter_gain(gain: float, dt: float) -> float:
    """The α-β filter's 1 − λ, with its poles λ = e^(−K_O dt): K_O's continuous pole at every rate."""
    return -math.expm1(-gain * dt)


def tool_force(terms: Terms, tau: np.ndarray) -> np.ndarray:
    """The force at the tool that a joint torque τ stands for, J̄ᵀτ (linear part, N): for τ = Jᵀ F, exactly F."""
    return tool_force_kernel(terms.packed, terms.layout.dtype, tau)


def tool_force_distance(terms: Terms, tau_a: np.ndarray, tau_b: np.ndarray) -> float:
    """‖J̄ᵀ(τ_a − τ_b)‖ (linear part, N): how far apart the tool forces of two joint torques are (one call a tick)."""
    return _tool_force_distance(terms.packed, terms.layout.dtype, tau_a, tau_b)


def tool_force_distances(packed: np.ndarray, layout: TermsLayout, tau_a: np.ndarray, tau_b: np.ndarray) -> np.ndarray:
    """`tool_force_distance` of many ticks in one call: `packed` (k, layout.size) holds one `Terms` buffer a row,
    `tau_a` and `tau_b` (k, nv) the torques."""
    return _tool_force_distances(packed, layout.dtype, tau_a, tau_b)


@kernel
def observe(packed, layout, previous, tau, state, dt, k, started):  # noqa: ANN001, ANN202
    """One observer update in place: the residual e_k = (p_k − p_{k−1}) / dt − (τ + Cᵀ v − g)_{k−1} filtered
    (skipped at the first update, which only records p and Cᵀ v − g); returns the new prediction."""
    t = packed.view(layout)[0]
    p = mat_vec(t.M, t.v)
    drift = mat_vec(t.C.T, t.v) - t.g
    if started:
        prediction = _filter_step(state, (p - previous[0]) / dt - (tau + previous[1]), dt, k)
    else:
        prediction = state[0] + state[1] * dt
    previous[0] = p
    previous[1] = drift
    return prediction


@kernel
def _unmodelled_steps(packed, layout, v_next, tau, state, dt, k):  # noqa: ANN001, ANN202
    """`_filter_step` of M (v_next − v)/dt + C v + g − τ at each row's terms state, in order."""
    predictions = np.empty(v_next.shape)
    for i in range(packed.shape[0]):
        t = packed[i].view(layout)[0]
        predictions[i] = _filter_step(state, mat_vec(t.M, (v_next[i] - t.v) / dt[i]) + t.nle - tau[i], dt[i], k[i])
    return predictions


@kernel
def _filter_step(state, sample, dt, k):  # noqa: ANN001, ANN202
    """One α-β step with both poles at 1 − k on state = (value, rate, last sample), in place; returns the one-period
    prediction as a new array."""
    lam = 1.0 - k
    alpha, beta = 1.0 - lam * lam, k * k
    predicted = state[0] + state[1] * dt
    innovation = sample - predicted
    state[0] = predicted + alpha * innovation
    state[1] = state[1] + (beta / dt) * innovation
    state[2] = sample
    return state[0] + state[1] * dt


@kernel
def tool_force_kernel(packed, layout, tau):  # noqa: ANN001, ANN202
    """`tool_force` inside a kernel: J̄ᵀτ's linear part (N) at the `Terms` buffer `packed`."""
    t = packed.view(layout)[0]
    force = np.zeros(3)
    for j in range(tau.shape[0]):
        force += t.Jbar[j, :3] * tau[j]
    return force


@kernel
def _tool_force_distance(packed, layout, tau_a, tau_b):  # noqa: ANN001, ANN202
    return np.sqrt(np.sum(tool_force_kernel(packed, layout, tau_a - tau_b) ** 2))


@kernel
def _tool_force_distances(packed, layout, tau_a, tau_b):  # noqa: ANN001, ANN202
    distances = np.empty(packed.shape[0])
    for i in range(packed.shape[0]):
        distances[i] = _tool_force_distance(packed[i], layout, tau_a[i], tau_b[i])
    return distances
