"""The external-torque observer against what MuJoCo applied: a push (`xfrc_applied`), a joint torque
(`qfrc_applied`), a payload the model lacks, nothing at all; and its filter's ramp tracking in closed form."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.world.plant import PlantOptions
from app.world.robots import get_scenario
from app.world.session import Session
from controllers import Goal
from controllers.observer import DisturbanceFilter, tool_force_distance, tool_force_distances


def still_session(**kwargs) -> Session:
    """The arm at q₀ with its goal (and reference) at the tool: it only moves when something pushes it."""
    scenario = get_scenario("reachable")
    session = Session(scenario, controller_name="proposed", **kwargs)
    pose = session.robot.tool_pose(scenario.q0)
    session.request(goal=Goal(R=pose.rotation, p=pose.translation))
    return session


def settle(session: Session, seconds: float) -> None:
    for _ in range(round(seconds * session.control_rate)):
        session.tick()


def tool_jacobian_transpose_force(session: Session, force: np.ndarray) -> np.ndarray:
    """Jᵀ F at the tool point from MuJoCo's own mapping (`mj_applyFT`), in the model's joint order."""
    sim = session.sim
    out = np.zeros(sim.model.nv)
    mujoco.mj_applyFT(sim.model, sim.data, force, np.zeros(3), sim.tool_position(), sim.model.site_bodyid[sim._site],
                      out)  # fmt: skip
    return out[sim.map.dof]


def test_estimate_of_an_undisturbed_arm_is_noise() -> None:
    """Moving toward the paper's goal with the barrier active, nothing external acts: τ̂ stays below 0.05 N·m."""
    session = Session(get_scenario("paper"), controller_name="proposed")
    worst = 0.0
    for _ in range(1500):
        tick = session.tick()
        worst = max(worst, float(np.abs(tick.tau_ext_estimate).max()))
    assert worst < 0.05


@pytest.mark.parametrize("force", [(0.0, 0.0, -40.0), (25.0, -15.0, 10.0)])
def test_a_held_push_is_estimated_as_its_joint_torque(force: tuple[float, float, float]) -> None:
    """A constant world-frame force on the tool point (applied by MuJoCo as `xfrc_applied`): after the filter's
    settling time τ̂ equals MuJoCo's Jᵀ F within 2 % (+0.05 N·m) while the arm yields to it, and the tool-force
    estimate J̄ᵀτ̂ equals F."""
    session = still_session()
    settle(session, 0.1)
    F = np.array(force)
    session.sim.set_push(F)
    settle(session, 0.15)  # ≫ 1/K_O = 5 ms; the arm yields slowly meanwhile
    tick = session.tick()
    expected = tool_jacobian_transpose_force(session, F)
    assert np.abs(tick.tau_ext_estimate - expected).max() <= 0.02 * np.abs(expected).max() + 0.05
    assert np.linalg.norm(tick.external_force_estimate - F) <= 0.02 * np.linalg.norm(F) + 0.05


def test_a_joint_torque_is_estimated_on_its_joint() -> None:
    """A torque on one joint through `qfrc_applied` (the mouse spring's channel) reads on that joint alone."""
    session = still_session()
    settle(session, 0.1)
    dof = session.sim.map.dof[3]
    session.sim.data.qfrc_applied[dof] = 2.5
    settle(session, 0.1)
    estimate = session.tick().tau_ext_estimate
    assert estimate[3] == pytest.approx(2.5, abs=0.02)
    assert np.abs(np.delete(estimate, 3)).max() < 0.02


def test_a_payload_reads_as_its_weight_less_what_the_model_carries() -> None:
    """A 2 kg point mass at the tool that only the plant has: once the arm has sagged to rest, τ̂ plus the weight of
    the share the model has learnt to carry (controllers/payload.py) is the payload's weight, −Jᵀ (0, 0, m g), with J
    the tool point's Jacobian, within 0.5 %. The model does carry some, so the rebase is exercised: counted twice or
    not at all, the carried weight would be off by its share."""
    session = still_session(plant=PlantOptions(payload_kg=2.0))
    settle(session, 4.0)
    tick = session.tick()
    carried = session.robot.payload
    assert np.abs(tick.v).max() < 0.05 and carried >= 0.5
    weight = tool_jacobian_transpose_force(session, np.array([0.0, 0.0, -2.0 * 9.81]))
    held = tick.tau_ext_estimate + (carried / 2.0) * weight
    assert np.abs(held - weight).max() <= 0.005 * np.abs(weight).max()


def test_filter_tracks_a_ramp_without_standing_error_and_is_off_at_zero_gain() -> None:
    """The α-β filter's prediction for the next period equals a ramp's next value once settled (a first-order
    low-pass would lag it by rate/K_O for good); with K_O = 0 it reads zero."""
    dt, gain, rate = 1e-3, 200.0, 50.0  # N·m/s
    f = DisturbanceFilter(1)
    for k in range(400):
        prediction = f.step(np.array([rate * k * dt]), dt, gain)
    assert prediction[0] == pytest.approx(rate * 400 * dt, abs=1e-6)
    off = DisturbanceFilter(1)
    assert off.step(np.array([3.0]), dt, 0.0)[0] == 0.0


def test_many_ticks_force_distances_are_each_ticks(robot) -> None:  # noqa: ANN001
    """`tool_force_distances` (a run's statistics fold a chunk of ticks in one call) equals `tool_force_distance`
    tick by tick, and a torque Jᵀ F reads as F."""
    rng = np.random.default_rng(8)
    terms = [robot.terms(q, np.zeros(7)) for q in rng.uniform(-2.0, 2.0, (6, 7))]
    forces = rng.normal(0.0, 30.0, (6, 3))
    tau_a = np.stack([t.J[:3].T @ f for t, f in zip(terms, forces)])
    tau_b = rng.normal(0.0, 1.0, (6, 7))
    distances = tool_force_distances(np.stack([t.packed for t in terms]), robot.layout, tau_a, tau_b)
    np.testing.assert_array_equal(distances, [tool_force_distance(t, a, b) for t, a, b in zip(terms, tau_a, tau_b)])
    zero = tool_force_distances(np.stack([t.packed for t in terms]), robot.layout, tau_a, np.zeros_like(tau_a))
    np.testing.assert_allclose(zero, np.linalg.norm(forces, axis=1), rtol=1e-9)


def test_a_runs_force_error_is_the_ideal_observer_stepped_tick_by_tick() -> None:
    """A run's `max_external_force_estimate_error` (RunStats folds chunks of ticks, the ideal observer of each
    chunk's last tick waiting for the next chunk) equals the error computed tick by tick: the observer's own
    filter fed M (v_next − v)/dt + C v + g − τ_applied, compared with the estimate at the tool. Folded at uneven
    points, under a push and a payload at 500 Hz, and with the plant's torque limits clipping τ."""
    from app.studies.experiment import RunStats

    session = Session(get_scenario("paper"), controller_name="proposed", control_rate=500.0,
                      plant=PlantOptions(payload_kg=1.5, torque_limits="gen3"))  # fmt: skip
    session.request(push=np.array([0.0, 40.0, -30.0]), push_duration=0.3)
    ticks = [session.tick() for _ in range(700)]
    assert any(tick.saturated for tick in ticks)
    dt, ideal = session.dt, DisturbanceFilter(7)
    errors = [tool_force_distance(ticks[0].terms, ticks[0].tau_ext_estimate, np.zeros(7))]
    for tick, after in zip(ticks, ticks[1:]):
        sample = tick.terms.M @ ((after.v - tick.v) / dt) + tick.terms.nle - tick.tau_applied
        ideal.step(sample, dt, session.params.observer_gain)
        errors.append(tool_force_distance(after.terms, after.tau_ext_estimate, ideal.prediction))
    stats = RunStats()
    for i, tick in enumerate(ticks):
        stats.add(tick, session.params.epsilon)
        if i in (0, 1, 57, 58, 300, 301, 302):
            stats.fold()
    stats.fold()
    assert stats.max_force_error == pytest.approx(max(errors), rel=1e-9)
    assert max(errors) > 1.0  # the push and the payload's onset are estimated with a lag: there is an error to find
