"""The proposed controller's promise — the QP solves, μ ≥ ε, V̇ ≤ 0 — over rates, random goals, pushes and
singular starts, in closed loop with MuJoCo; and the loop's own guards (bad requests, MuJoCo instability)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.studies import experiment
from app.world.robots import get_scenario
from app.world.session import Session
from controllers import Goal

pytestmark = pytest.mark.slow

EPS = 0.03
# Four fixed push directions (world frame): up-and-aside, along the paper's stretch, down-diagonal, down.
PUSH_DIRECTIONS = np.array([(0.189, -0.198, 0.962), (-0.6, 0.8, 0.0), (0.577, 0.577, -0.577), (0.0, 0.0, -1.0)])
PUSH_DIRECTIONS /= np.linalg.norm(PUSH_DIRECTIONS, axis=1)[:, None]


def random_goals(n: int, seed: int, r_min: float = 0.3, r_max: float = 1.6) -> list[Goal]:
    """Positions uniform (by volume) in a shell around (0, 0, 0.3) with z ≥ 0.05; rpy (π, 0, yaw uniform)."""
    rng = np.random.default_rng(seed)
    goals = []
    while len(goals) < n:
        direction = rng.normal(size=3)
        p = np.array([0.0, 0.0, 0.3]) + rng.uniform(r_min**3, r_max**3) ** (1 / 3) * direction / np.linalg.norm(direction)
        if p[2] >= 0.05:
            goals.append(Goal.from_rpy(np.array([np.pi, 0.0, rng.uniform(-np.pi, np.pi)]), p))
    return goals


def assert_promise_kept(s: dict) -> None:
    assert not s["diverged"], s["divergence"]
    assert s["qp_failures"] == 0 and s["fallback_steps"] == 0
    assert s["steps_vdot_positive"] == 0 and s["max_vdot"] <= 1e-6
    assert s["min_mu"] >= 0.98 * s["epsilon"]


@pytest.mark.parametrize("rate", [200.0, 250.0, 333.0, 500.0, 1000.0, 2000.0])
def test_proposed_on_paper_at_every_rate(rate: float) -> None:
    """At 500 and 2000 Hz piqp used to stall on well-posed QPs; below ~400 Hz eq. 9's damping is sampled too
    slowly (the summary's margin says so), and the QP controllers lower it (sampling.py) and stay bounded."""
    session = Session(get_scenario("paper"), controller_name="proposed", control_rate=rate)
    s = experiment.run(session, 10.0)
    assert s["steps"] == round(10.0 * rate)
    assert_promise_kept(s)
    assert s["relaxed_steps"] == 0 and s["joint_limit_steps"] == 0
    assert (s["min_sampling_margin"] < 1.0) == (rate < 400.0)


def test_proposed_on_random_goals() -> None:
    """30 seeded goals in the 0.3–1.6 m shell, 5 s each at 1 kHz from the paper's q₀ (the full 200-goal figures
    are in docs/studies.md): every run keeps the promise and never reaches a joint range."""
    for k, goal in enumerate(random_goals(30, seed=2026)):
        session = Session(get_scenario("paper"), controller_name="proposed", goal=goal)
        s = experiment.run(session, 5.0)
        assert_promise_kept(s)
        assert s["joint_limit_steps"] == 0 and s["relaxed_steps"] == 0, f"goal {k}: {goal.p}"


def pushed_run(scenario: str, force: float) -> tuple[dict, np.ndarray]:
    """10 s of proposed with 0.2 s pushes at t = 2, 4, 6, 8 s along PUSH_DIRECTIONS; the summary and V per tick."""
    session = Session(get_scenario(scenario), controller_name="proposed")
    V = []

    def on_tick(tick) -> None:
        V.append(tick.command.V)
        k = round(tick.t * session.control_rate)
        if k % 2000 == 0 and 2000 <= k <= 8000:
            session.request(push=force * PUSH_DIRECTIONS[k // 2000 - 1], push_duration=0.2)

    return experiment.run(session, 10.0, on_tick=on_tick), np.array(V)


@pytest.mark.parametrize("scenario", ["paper", "reachable"])
def test_proposed_recovers_from_60_newton_pushes(scenario: str) -> None:
    """Each push's impulse (12 N·s) sends the joints past 50 rad/s for a few ms; the blow-up test excuses that
    for 1 s after a push, and V must fall below 10 % of the push's peak before the next push begins."""
    s, V = pushed_run(scenario, 60.0)
    assert not s["diverged"], s["divergence"]
    assert s["qp_failures"] == 0 and s["fallback_steps"] == 0
    t = np.arange(V.shape[0]) / 1000.0
    for start in (2.0, 4.0, 6.0, 8.0):
        window = (t >= start) & (t < start + 2.0)
        after = (t >= start + 0.2) & (t < start + 2.0)
        assert V[after].min() < 0.1 * V[window].max(), f"push at {start} s"


@pytest.mark.parametrize("q0", [np.zeros(7), np.array([0.0, 0.002, 0.0, -0.003, 0.0, 0.002, 0.0])],
                         ids=["q=0", "mu=1e-9"])  # fmt: skip
def test_proposed_leaves_a_singular_start(q0: np.ndarray) -> None:
    """At q = 0 ∇μ vanishes, so no barrier row can act: the recovery posture law takes the arm out (relaxed
    steps), the QP takes over at μ = ε and keeps it there. u_r keeps V̇ ≤ 0 on the recovery's steps too (the
    law's own u_r had V̇ > 0 on 332 of them, up to 21 W)."""
    scenario = replace(get_scenario("reachable"), q0=q0)
    session = Session(scenario, controller_name="proposed")
    mu = []
    s = experiment.run(session, 2.0, on_tick=lambda tick: mu.append(tick.command.mu))
    assert not s["diverged"] and s["qp_failures"] == 0
    assert s["min_mu"] < 1e-6 and s["relaxed_steps"] > 0
    assert s["steps_vdot_positive"] == 0
    first_safe = next(k for k, m in enumerate(mu) if m >= EPS)
    assert first_safe < 1500 and min(mu[first_safe:]) >= 0.98 * EPS


def test_bad_requests_are_refused() -> None:
    session = Session(get_scenario("reachable"), controller_name="proposed")
    for force, duration in (([np.nan, 0, 0], 0.2), ([np.inf, 0, 0], 0.2), ([1e9, 0, 0], 0.2), ([1, 2], 0.2),
                            ([10, 0, 0], 0.0), ([10, 0, 0], np.inf)):  # fmt: skip
        with pytest.raises(ValueError, match="push"):
            session.request(push=np.array(force, dtype=float), push_duration=duration)
    for R, p in ((np.eye(3), [np.nan, 0, 0]), (np.eye(3), [1e9, 0, 0]), (2 * np.eye(3), [0.3, 0, 0.3])):
        with pytest.raises(ValueError, match="goal"):
            Goal(R=R, p=np.array(p))
    s = experiment.run(session, 0.1)  # nothing refused reached the loop
    assert not s["diverged"] and s["steps"] == 100


def test_mujoco_instability_is_divergence() -> None:
    """A wrench no controller could resist (1e12 N on the tool body, set on the plant directly) makes MuJoCo
    reset the state to qpos0 = 0 with a warning; the run must report it as divergence, not carry on at q = 0."""
    session = Session(get_scenario("reachable"), controller_name="proposed")
    experiment.run(session, 0.05)
    session.sim.data.xfrc_applied[session.sim._tool_body, :3] = 1e12
    s = experiment.run(session, 0.05)
    assert s["diverged"] and s["divergence"].startswith("mujoco: ")


def test_qp_torque_limits_keep_tau_inside_the_gen3_box() -> None:
    """With the Gen3's motor limits as QP rows (`--qp-torque-limits`) the proposed controller's τ stays inside
    them where the plant would otherwise clamp it; the run keeps the promise and reports the plant it had."""
    from app.world.plant import PlantOptions

    session = Session(get_scenario("paper"), controller_name="proposed", plant=PlantOptions(torque_limits="gen3"),
                      qp_torque_limits=True)  # fmt: skip
    limits = session.sim.plant_config.torque_limits
    worst = []
    s = experiment.run(session, 3.0, on_tick=lambda tick: worst.append(np.max(np.abs(tick.command.tau) / limits)))
    assert_promise_kept(s)
    assert max(worst) <= 1.0 + 1e-6 and s["saturated_steps"] == 0
    assert s["qp_torque_limits"] and s["plant"]["torque_limits"] == "gen3"
