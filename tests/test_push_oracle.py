"""`scripts/push_oracle.py`: its rollout is the run's own plant, and what it finds is a torque program the arm
really follows within the motors (checked by stepping the app's `Sim` with it)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import mujoco
import numpy as np
import pytest

from app.studies.experiment import Push
from app.studies.runspec import RunSpec

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def oracle() -> ModuleType:
    """scripts/push_oracle.py as a module (scripts/ is not a package)."""
    spec = importlib.util.spec_from_file_location("push_oracle", ROOT / "scripts" / "push_oracle.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["push_oracle"] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def window(oracle: ModuleType):
    """A 60 N push, 80 ms, on the arm within the Gen3's torque limits (a seeded direction no other test uses)."""
    direction = np.random.default_rng(4242).standard_normal(3)
    force = tuple(60.0 * direction / np.linalg.norm(direction))
    spec = RunSpec(controller="proposed", scenario="reachable", duration=0.5, pushes=(Push(0.1, force, 0.08),),
                   torque_limits="gen3", qp_torque_limits=True)  # fmt: skip
    return oracle.push_window(spec, tail=0.02)


def test_the_rollout_replays_the_run(oracle: ModuleType, window) -> None:
    assert window.torques.shape == window.speeds.shape == (100, 7)
    replayed = oracle.Rollout(window).speeds(window.torques)
    np.testing.assert_allclose(replayed, window.speeds, rtol=0, atol=1e-7)


def test_the_program_found_is_within_the_box_and_the_sim_follows_it(oracle: ModuleType, window) -> None:
    rollout = oracle.Rollout(window)
    torques, peak, _ = oracle.improve(rollout, window.torques, segment=10, iterations=3)
    assert peak < window.peak  # a lower peak than the controller's, found within the box
    assert (np.abs(torques) <= rollout.limits + 1e-9).all()
    # Stepped by the app's plant (its own push and motor clamp), from the same state.
    sim = window.session.sim
    d = sim.data
    d.qpos[:], d.qvel[:], d.act[:], d.time = window.state
    mujoco.mj_forward(sim.model, d)
    speeds = []
    sim.set_push(window.force)
    for k, tau in enumerate(torques):
        if k == window.push_ticks:
            sim.set_push(np.zeros(3))
        assert not sim.set_torque(tau)  # within the limits: the motors deliver it unclipped
        sim.step(1)
        speeds.append(sim.state()[1])
    assert np.abs(np.array(speeds)).max() == pytest.approx(peak, abs=1e-6)


def test_where_the_motors_can_hold_the_push_the_brake_holds_the_arm(oracle: ModuleType, window) -> None:
    """This push asks at most 65 % of any motor to hold the arm still (|g − Jᵀf| ≤ 0.65 τ_max at the push's start):
    the brake that knows it stops the arm within the box, where the controller yields to it (eq. 9 is compliant)."""
    rollout = oracle.Rollout(window)
    sim = window.session.sim
    d = mujoco.MjData(sim.model)
    d.qpos[:] = window.state[0]
    mujoco.mj_forward(sim.model, d)
    jac = np.zeros((3, sim.model.nv))
    mujoco.mj_jacSite(sim.model, d, jac, None, rollout.site)
    assert (np.abs(d.qfrc_bias - jac.T @ window.force) <= 0.65 * rollout.limits).all()
    brake = rollout.brake()
    assert (np.abs(brake) <= rollout.limits + 1e-9).all()
    start_speed = np.abs(window.state[1]).max()
    assert np.abs(rollout.speeds(brake)).max() < start_speed < 0.05 * window.peak


def test_the_causal_planner_hands_the_plant_on_from_plan_to_plan(oracle: ModuleType, window) -> None:
    """With no planning steps the receding-horizon planner applies the controller's own torques, 10 ticks a plan, each
    from where the last left the plant and with the push's remaining ticks: the run's own peak again."""
    horizon = window.torques.shape[0]  # the first plan holds all of them; a shorter one pads with its last torque
    assert oracle.replan(window, horizon, every=10, segment=10, iterations=0) == pytest.approx(window.peak, abs=1e-6)
