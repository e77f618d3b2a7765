"""The reference system's compiled SO(3) maps and its step, against pinocchio's exp3/log3 (an independent
implementation), including the angles where a careless formula loses digits: near 0 and near π."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers import Goal, ReferenceState, nominal_input
from controllers.so3 import exp3, log3

ANGLES = [0.0, 1e-12, 1e-8, 1e-5, 1e-4, 1e-3, 0.3, 2.0, 2.6, np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-8, np.pi]


def random_axes(n: int, seed: int) -> np.ndarray:
    axes = np.random.default_rng(seed).normal(size=(n, 3))
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)


@pytest.mark.parametrize("angle", ANGLES)
def test_exp3_and_log3_match_pinocchio(angle: float) -> None:
    for axis in random_axes(50, seed=int(angle * 1e6) % 1000):
        w = angle * axis
        R = pin.exp3(w)
        assert np.abs(exp3(w) - R).max() <= 1e-15
        ours, theirs = log3(R), pin.log3(R)
        if angle == np.pi:  # w and −w are the same rotation
            assert min(np.abs(ours - theirs).max(), np.abs(ours + theirs).max()) <= 1e-12
        else:
            assert np.abs(ours - theirs).max() <= 1e-10
        assert np.abs(pin.exp3(ours) - R).max() <= 1e-14


def _held(ref: ReferenceState, u_r: np.ndarray, dt: float, n: int = 2000) -> np.ndarray:
    """R after dt with ω(t) = ω_r + t α held: Ṙ = [ω(t)] R in n exact-exponential substeps (midpoint ω each)."""
    R, h = ref.R, dt / n
    for k in range(n):
        R = pin.exp3((ref.xi[3:] + (k + 0.5) * h * u_r[3:]) * h) @ R
    return R


def test_reference_step_is_the_zero_order_hold_and_nominal_input_matches_pinocchio() -> None:
    """One period of u_r held: ξ and p exactly as the double integrator moves (p + v dt + ½ u dt²), R as Ṙ = [ω]R
    integrated finely (to O(dt³), ~1e-10 here). The semi-implicit step this replaced was off by ½ u dt² (~5e-7)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        ref = ReferenceState(pin.exp3(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=6))
        goal = Goal(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        u_r, dt = rng.normal(size=6), 1e-3
        step = ref.integrate(u_r, dt)
        assert np.allclose(step.xi, ref.xi + u_r * dt, rtol=0, atol=1e-15)
        assert np.allclose(step.p, ref.p + ref.xi[:3] * dt + 0.5 * u_r[:3] * dt**2, rtol=0, atol=1e-15)
        assert np.abs(step.R - _held(ref, u_r, dt)).max() <= 1e-9
        error = np.concatenate([ref.p - goal.p, pin.log3(ref.R @ goal.R.T)])
        assert np.allclose(nominal_input(ref, goal, 2.0, 3.0), -2.0 * error - 3.0 * ref.xi, atol=1e-12)
