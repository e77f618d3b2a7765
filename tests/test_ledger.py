"""The passivity ledger (app/world/ledger.py): exact with no external force, S against MuJoCo's own forces, and
the margin under pushes.

Observed (3 s runs, 1 kHz): with no external force L ≤ 0 exactly (max L = 0, V never rises) for proposed
on `paper` and for unconstrained on `paper` until just before its singular blow-up; on `reachable` max
L = 4.3e-8 J for unconstrained, the zero-order hold's (5.8e-9 J before the reference moved with the period's
mean twist), and 1.5e-12 J for proposed, whose energy account gives it back (4.3e-8 J before the account; before
the QP of terms, proposed's V̇ ≤ 0 row held V̇ = 0 in the model while the hold let V creep up to 2.1e-5 J). Under four 20 N pushes on `reachable` the unconstrained law's
max L is 8.9e-7 J against 9.7 J supplied (7.4e-7 before the reference's step; 7.0e-7 with RK4 plant
steps); under the guarantee tests' four 60 N pushes proposed keeps
max L = 0 (`paper`, 84 J supplied) and 2.1e-7 J (`reachable`, 80 J).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from app.studies import experiment
from app.studies.experiment import Push
from app.studies.runspec import RunSpec, execute
from app.world.drag import Spring
from app.world.plant import PlantOptions
from app.world.robots import Scenario, get_scenario
from app.world.session import RELEASE, Session
from controllers import Goal, RobotModel
from tests.gen3 import Q0_PAPER, ROBOT_XML


def run(session: Session, duration: float, schedule: dict[int, dict] | None = None, on_tick=None) -> dict:
    """Run `session`, making the requests `schedule[step]` before tick number `step` (0-based)."""
    schedule = dict(schedule or {})
    count = [0]

    def tick_hook(tick) -> None:
        if on_tick is not None:
            on_tick(tick)
        count[0] += 1
        if count[0] in schedule:
            session.request(**schedule.pop(count[0]))

    if 0 in schedule:
        session.request(**schedule.pop(0))
    return experiment.run(session, duration, on_tick=tick_hook)


@pytest.mark.parametrize(
    "controller, scenario, duration, bound_J",
    [
        ("proposed", "paper", 3.0, 1e-12),
        ("proposed", "reachable", 3.0, 1e-10),  # the energy account (controllers/energy_account.py)
        ("unconstrained", "paper", 0.55, 1e-12),  # it blows up at the singularity at 0.61 s
        ("unconstrained", "reachable", 3.0, 1e-7),
    ],
)
def test_with_no_external_force_the_margin_stays_within_discretisation(controller, scenario, duration, bound_J):
    session = Session(get_scenario(scenario), controller_name=controller)
    V = []
    summary = run(session, duration, on_tick=lambda tick: V.append(tick.command.V))
    assert not summary["diverged"] and summary["joint_limit_steps"] == 0
    assert session.ledger.supplied == 0.0  # nothing outside the model acted, so L = V − V(t₀)
    assert summary["max_passivity_margin"] == pytest.approx(max(V) - V[0], abs=1e-15)
    assert summary["max_passivity_margin"] <= bound_J


def near_limit_scenario() -> Scenario:
    """The paper's posture with joint 6 at −2.06 rad (its range ends at −2.09), holding its tool pose."""
    q0 = Q0_PAPER.copy()
    q0[5] = -2.06
    pose = RobotModel.from_mjcf(ROBOT_XML).tool_pose(q0)
    return Scenario("near_limit", "joint 6 near its range", q0, pin.rpy.matrixToRpy(pose.rotation), pose.translation.copy())


class MujocoLedger:
    """S computed independently from MuJoCo's own data after each tick (one Euler plant step a tick): the external
    torque as MuJoCo applied it (qfrc_applied + xfrc_applied through `mj_jacBodyCom` + every constraint row's
    efc_Jᵀ efc_force, joint limits and dry friction + the damping −D v⁺ of Euler's implicit step) and J, M from
    `mj_jacSite` / `mj_fullM`, not pinocchio."""

    def __init__(self, session: Session) -> None:
        self.session, self.S = session, 0.0
        m = session.sim.model
        self.jacp, self.jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self.M = np.zeros((m.nv, m.nv))

    def __call__(self, tick) -> None:
        s = self.session
        m, d, dof = s.sim.model, s.sim.data, s.sim.map.dof
        tau = d.qfrc_applied.copy()
        for body in np.flatnonzero(np.abs(d.xfrc_applied).sum(axis=1)):
            mujoco.mj_jacBodyCom(m, d, self.jacp, self.jacr, body)
            tau += self.jacp.T @ d.xfrc_applied[body, :3] + self.jacr.T @ d.xfrc_applied[body, 3:]
        if d.nefc:
            tau += d.efc_J.reshape(d.nefc, m.nv).T @ d.efc_force[: d.nefc]
        tau -= m.dof_damping * d.qvel
        mujoco.mj_jacSite(m, d, self.jacp, self.jacr, m.site("tool").id)
        J = np.vstack([self.jacp, self.jacr])[:, dof]
        mujoco.mj_fullM(m, d, self.M)
        Minv = np.linalg.inv(self.M[np.ix_(dof, dof)])
        Jbar_T = np.linalg.inv(J @ Minv @ J.T) @ J @ Minv
        xdot_mid = J @ (0.5 * (tick.v + d.qvel[dof])) - 0.5 * (tick.reference.xi + s.reference.xi)
        self.S += m.opt.timestep * float((Jbar_T @ tau[dof]) @ xdot_mid)


@pytest.mark.parametrize("friction, damping", [(0.0, 0.0), (0.3, 0.0), (0.0, 0.1)])
def test_supplied_energy_matches_mujocos_own_forces(friction: float, damping: float) -> None:
    """A push, a moving mouse spring on the forearm and joint-limit forces; with dry friction or joint damping on,
    their torques count as supplied too (the controller's model has neither)."""
    plant = PlantOptions(joint_friction=friction, joint_damping=damping)
    session = Session(near_limit_scenario(), controller_name="unconstrained", plant=plant)
    forearm = session.sim.model.body("forearm_link").id
    grab = lambda target: {"drag": Spring(1, forearm, np.array([0.0, -0.1, 0.0]), np.array(target))}  # noqa: E731
    reference = MujocoLedger(session)
    schedule = {0: {"push": np.array([0.0, 30.0, 0.0]), "push_duration": 0.3}, 400: grab([0.3, 0.2, 0.5]),
                600: grab([0.2, 0.1, 0.6]), 800: {"drag": RELEASE}}  # fmt: skip
    summary = run(session, 1.2, schedule, on_tick=reference)
    assert not summary["diverged"] and summary["joint_limit_steps"] > 20
    assert abs(reference.S) > 1.0
    assert session.ledger.supplied == pytest.approx(reference.S, rel=1e-6)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_unconstrained_stays_passive_under_20_N_pushes(integrator: str) -> None:
    """Also with RK4 plant steps, whose four stages the ledger takes at each step's start (max L 8.9e-7 J with
    Euler, 7.0e-7 J with RK4, of 9.7 J supplied)."""
    pushes = [(1, 0, 0), (0, -1, 0), (0, 0, 1), (-1, 1, 0)]
    schedule = {500 + 1000 * i: {"push": 20.0 * np.array(d) / np.linalg.norm(d), "push_duration": 0.2}
                for i, d in enumerate(pushes)}  # fmt: skip
    session = Session(get_scenario("reachable"), controller_name="unconstrained", integrator=integrator)
    summary = run(session, 4.5, schedule)
    assert not summary["diverged"]
    assert summary["max_abs_supplied_energy"] > 1.0  # the pushes did supply energy ...
    assert summary["max_passivity_margin_rel"] <= 1e-2  # ... and V rose by no more than that


def test_the_ledger_restarts_on_reset_controller_switch_and_request() -> None:
    session = Session(get_scenario("reachable"), controller_name="unconstrained")
    run(session, 0.3, {0: {"push": np.array([20.0, 0.0, 0.0])}})
    assert session.ledger.supplied > 0.01
    for request in ({"restart_ledger": True}, {"controller": "proposed"}, {"reset": True}):
        run(session, 0.2, {0: {"push": np.array([0.0, 0.0, 20.0]), "push_duration": 0.1}})
        assert session.ledger.supplied != 0.0
        session.request(**request)
        tick = session.tick()
        assert tick.supplied_energy == 0.0 and tick.passivity_margin == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["paper", "reachable"])
def test_proposed_stays_passive_under_the_guarantee_tests_60_N_pushes(scenario: str) -> None:
    from tests.test_guarantees import PUSH_DIRECTIONS

    schedule = {2000 * (k + 1): {"push": 60.0 * PUSH_DIRECTIONS[k], "push_duration": 0.2} for k in range(4)}
    summary = run(Session(get_scenario(scenario), controller_name="proposed"), 10.0, schedule)
    assert not summary["diverged"], summary["divergence"]
    assert summary["max_abs_supplied_energy"] > 10.0
    assert summary["max_passivity_margin_rel"] <= 1e-2


def test_a_joint_range_held_against_an_unreachable_goal_creates_no_energy() -> None:
    """Undisturbed, 3 s: joint 6 at its range's barrier while the goal (1.6 m up) pulls. The range row and the V̇ row
    bound on ~2,700 ticks with V̇ = 0 at every sample, while x̃̇ reversed every period and V rose 1.2e-4 J; the hold
    row (controllers/task_qp.py `hold_value`) keeps V's change over each period ≤ 0 to second order. The bound is
    the ledger criterion's: 1 % of the 1 mJ floor."""
    session = Session(get_scenario("reachable"))
    session.request(goal=Goal.from_rpy([np.pi, 0.0, -2.252], [0.107, 0.023, 1.620]))
    passive = []
    summary = run(session, 3.0, on_tick=lambda tick: passive.append(tick.command.passivity_active))
    assert not summary["diverged"] and session.ledger.supplied == 0.0
    assert sum(passive) > 1000  # the rows bind: the case is the cycle, not a goal that lets them go
    assert summary["max_passivity_margin"] <= 1e-5


def test_with_damping_and_friction_on_rk4_steps_the_friction_rows_answer_the_damping_force() -> None:
    """RK4 steps hold the implicit damping force (app/world/sim.py); the friction rows' force the ledger counts must
    be that of the solve with it. Read from the solve without it (b7fc3be), this pushed run at 2 N·m·s/rad and
    2 N·m (sweep seed 8989) created 0.41 J in 3 s, 0.033 of the energy in play (0.13 over these 1.2 s), 6 mJ a tick
    while the push lasted, the same at RK4 steps of 0.1 ms: no step error, the friction's answer to the damping went
    uncounted."""
    spec = RunSpec(goal_position=(-0.748, 0.812, 0.822), goal_rpy=(np.pi, 0.0, 2.029), duration=1.2,
                   pushes=(Push(0.75, (-14.96, 23.88, -10.28), 0.2),), joint_damping=2.0, joint_friction=2.0)  # fmt: skip
    s = execute(spec)
    assert spec.integrator == "rk4" and not s["diverged"]
    assert s["max_abs_supplied_energy"] > 0.5
    assert s["max_passivity_margin_rel"] <= 1e-4
