"""What the model does not know: pushes, the mouse spring, payloads, the slider corners and the motors' limits,
one seeded closed-loop case per root cause the issue measured (the wide study is `passivity-cbf sweep`; docs/guarantees.md).

Each case failed on main 3ad86d2: the payload ran away (joint speed, 0.97–1.95 s), the pushes at the barrier
reached 10⁴ N·m and 10² rad/s, the overhead spring supplied a ledger L of 80 J, w₁ = 10³ diverged at 0.54 s on
`paper`, K_P^ref = 20 with K_D^ref = 0.5 swung the joints past 50 rad/s. The loaded drag failed on 77fb972."""

from __future__ import annotations

import numpy as np
import pytest

from app.studies.experiment import Drag, Push
from app.studies.runspec import RunSpec, execute
from controllers.reference import reference_input

pytestmark = pytest.mark.slow

# Push directions (world frame) none of the guarantee tests or the documented studies (docs/) use.
DIRECTIONS = np.array([(0.42, 0.81, -0.41), (-0.73, 0.12, 0.67), (0.05, -0.93, -0.36)])
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=1)[:, None]


def assert_robust(s: dict, *, recovered_within: float = 0.5, passive: bool = True) -> None:
    """The issue's criteria for one run: bounded, no QP failure, every joint ≤ 20 rad/s, μ ≥ 0.98 ε again within
    0.5 s of the disturbance's end and on every step after, and (without a payload) L ≤ 1 % of the energy in play."""
    assert not s["diverged"], s["divergence"]
    assert s["qp_failures"] == 0 and s["fallback_steps"] == 0
    assert s["max_joint_speed"] <= 20.0
    assert s["mu_recovery_s"] <= recovered_within
    if passive:
        assert s["max_passivity_margin_rel"] <= 1e-2


@pytest.mark.parametrize("scenario, kg", [("reachable", 2.0), ("paper", 4.0)])
def test_a_payload_no_longer_runs_away(scenario: str, kg: float) -> None:
    """Root cause: the rows predicted the command's acceleration, which a payload's weight keeps M⁻¹τ_ext away
    from the plant's, so joint 6's range row bound a radian from its range and the reference absorbed it."""
    s = execute(RunSpec(scenario=scenario, duration=3.0, payload_kg=kg))
    assert_robust(s, passive=False)
    assert s["mu_settled_after_s"] <= 0.5 and s["steps_vdot_positive"] == 0


def test_a_payload_hangs_the_tool_m_g_over_k_p_below_its_reference() -> None:
    """`max_reference_gap_m`, the measure of a reference wound up against a disturbance: a payload the model does not
    carry stretches the task spring by m g / K_p and no further (at rest, K_p (p_r − p) carries the weight at the tool), and the
    summary's figure is the largest ‖p_r − p‖ of the run's ticks and its end, the tool placed by pinocchio's own
    kinematics."""
    spec = RunSpec(scenario="reachable", duration=4.0, payload_kg=1.0)
    session = spec.session()
    session.params = session.params.with_(payload_window=0.0)  # the model learns none of it (controllers/payload.py)
    gaps: list[float] = []
    s = execute(spec, session=session, on_tick=lambda tick: gaps.append(
        float(np.linalg.norm(tick.reference.p - session.robot.tool_pose(tick.q).translation))))
    sag = spec.payload_kg * 9.81 / session.params.kp_lin
    assert s["max_reference_gap_m"] == pytest.approx(max(*gaps, s["final_reference_position_error_m"]), rel=1e-12)
    assert s["final_reference_position_error_m"] == pytest.approx(sag, rel=1e-2)
    assert sag <= s["max_reference_gap_m"] <= 1.1 * sag


def test_a_loaded_arm_falling_toward_the_barrier_is_braked_in_time() -> None:
    """Root cause: within the Gen3's motors, 4 kg left the ECBF's demand out of their reach by the time it rose: the
    arm sagged toward ε faster than the box could stop (sweep seed 9292: 25 of 500 runs recovered late; here μ fell
    to 0.948 ε at 0.89 s). The braking barrier (barrier.py) asks for the stop while ā can still make it."""
    spec = RunSpec(scenario="reachable", duration=1.5, payload_kg=4.0, torque_limits="gen3", qp_torque_limits=True,
                   goal_position=(0.3384757332621572, 0.5270500767836569, 0.24890985466186777),
                   goal_rpy=(np.pi, 0.0, -0.20360210592294514))  # fmt: skip
    s = execute(spec)
    assert_robust(s, passive=False)
    assert s["min_mu"] >= 0.98 * s["epsilon"] and s["max_abs_tau"] <= 39.0


def test_a_loaded_arm_the_motors_cannot_hold_keeps_mu_once_the_model_learns_its_payload() -> None:
    """Root cause: 4 kg that the model lacks make the wrist some 100 times heavier than the model believes, so the
    plant answers a command change with a small fraction of the rows' prediction and τ̂ catches up only at K_O times
    that fraction. Within the Gen3's motors, with joint 2 at its limit, the arm falls and the μ row, met with wrist
    accelerations of 10³ rad/s² the plant does not follow, let μ slide to 0.86 ε at 2.7 s (sweep seed 3132, one of
    12 late of 200; told half the payload, the model held all 12). The payload estimate (controllers/payload.py)
    learns a share of it from the arm's own motion: μ ≥ 0.98 ε from 0.5 s on."""
    spec = RunSpec(scenario="reachable", duration=3.0, payload_kg=4.0, torque_limits="gen3", qp_torque_limits=True,
                   goal_position=(-0.812895226359209, -0.812572187142309, 1.193834817826988),
                   goal_rpy=(np.pi, 0.0, 1.8743614888162456))  # fmt: skip
    s = execute(spec)
    assert_robust(s, passive=False)
    assert s["max_abs_tau"] <= 39.0 and s["max_model_payload_kg"] <= 4.0


def test_a_drag_on_a_loaded_arm_stays_bounded() -> None:
    """Root cause: with 0.01 kg·m² added to the QP's metric (the wrist's M₇₇ is 6e-4) the loop from a binding
    row's plant prediction through the observer's one-period-old τ̂ could exceed unit gain once a payload made
    the plant heavier than the model. A 120 N drag on an arm carrying 2.5 kg (the review sweep's seed 9090)
    reached 131 rad/s and 5.8e3 N·m; in Gauss's metric M that loop contracts for any payload (task_qp)."""
    drag = Drag(0.75, (0.026783340299665084, -0.017080907463574664, 0.29831341787223237), 120.0, 0.3, 1.0)
    s = execute(RunSpec(scenario="reachable", duration=3.0, payload_kg=2.5, drags=(drag,),
                        goal_position=(-1.3895221530087676, -0.5263726485871374, 0.525132617279847),
                        goal_rpy=(np.pi, 0.0, -3.0572041091713693)))  # fmt: skip
    assert_robust(s, passive=False)
    assert s["min_mu_disturbed"] >= 0.9 * s["epsilon"] and s["steps_vdot_positive"] == 0


def test_a_released_drag_on_a_loaded_arm_gives_mu_back_in_time() -> None:
    """Root cause: a 4 kg payload makes the plant answer a command change with a fraction κ of what the model
    predicts, so the observer's estimate of the payload's inertial torque closes at K_O κ, not K_O. At K_O = 200 1/s
    a swing along the barrier after the release (τ̂ on joint 2 from 49 to −13 N·m in 15 ms) left the row's
    prediction behind and μ dipped to 0.970 ε 0.64 s after the release (sweep seed 4545, one of 4 late of 400
    loaded drags there). K_O = 400 1/s (observer.py): μ ≥ 0.98 ε throughout."""
    drag = Drag(0.75, (0.007262230900237176, 0.12501307750286225, 0.2726150957955465), 150.0, 0.3, 1.0)
    s = execute(RunSpec(scenario="reachable", duration=3.0, payload_kg=4.0, drags=(drag,),
                        goal_position=(1.3206249031083765, -0.15971080095756848, 1.0586208323270885),
                        goal_rpy=(np.pi, 0.0, 2.0240784651037025)))  # fmt: skip
    assert_robust(s, passive=False)
    assert s["min_mu"] >= 0.98 * s["epsilon"] and s["steps_vdot_positive"] == 0


def test_a_cheap_reference_under_a_drag_on_a_loaded_arm_stays_bounded() -> None:
    """Root cause: minimised over u_r, the paper's two blocks charged the arm's task-space acceleration only
    w₁ ‖Δu_r‖² (m/s², no inertia), its null-space motion w₂ in M. At the page's corner w₁ = 0.01, w₂ = 1000 a
    binding joint-range row was met by accelerating the whole arm through the task space, u_r of 10²–10³ m/s²
    and τ alternating from tick to tick: a 150 N drag on an arm carrying 4 kg (sweep seed 5151) diverged at
    537 rad/s and 2.4e4 N·m. The third block charges the arm's departure from eq. 9 toward u_nom at σ w₂ in M."""
    drag = Drag(0.75, (-0.0945170399410292, 0.1502686801047424, -0.2418384852341837), 150.0, 0.3, 1.0)
    s = execute(RunSpec(scenario="reachable", duration=2.6, payload_kg=4.0, drags=(drag,), epsilon=0.06, w1=0.01,
                        w2=1000.0, kp_ref=0.5, kd_ref=20.0,
                        goal_position=(1.18945477721879, 0.6848159421048573, 0.24227932970713104),
                        goal_rpy=(np.pi, 0.0, 0.9940764899780916)))  # fmt: skip
    assert_robust(s, passive=False)
    assert s["min_mu_disturbed"] >= 0.9 * s["epsilon"] and s["steps_vdot_positive"] == 0


@pytest.mark.parametrize("goal, yaw, w2, offset", [
    ((0.5252441676619762, -0.7751463406124718, 0.1332249864719286), -2.22652141695586, 1000.0,
     (0.2848584204896404, -0.07287238680327783, 0.05954238421276635)),  # seed 4343: 1.07e4 N·m for one tick
    ((-1.400502579726465, -0.6718256511046269, 0.17616846360788768), 0.6622690412038477, 10.0,
     (0.20531452690021837, -0.12811951104795194, 0.17728884886696405)),  # seed 6262: diverged, 1.07e5 N·m
], ids=["spike", "diverged"])  # fmt: skip
def test_rows_that_meet_only_far_away_are_priced_not_bought_at_the_far_corner(goal: tuple, yaw: float, w2: float,
                                                                             offset: tuple) -> None:  # fmt: skip
    """Root cause: at the page's far corner (ε = 0.005, w₁ = 0.01, K_P^ref = 20, K_D^ref = 0.5) on an arm carrying
    4 kg under a 150 N drag, the μ row's braking barrier, two joint-range rows and a joint-speed row bound
    together with whitened normals nearly dependent (smallest singular value 0.008 on seed 4343): their exact
    intersection cost multipliers of 3.7e6 against a range row's price of 1e5, and on the unlimited plant the
    step asked 1.07e4 N·m for one tick (seed 4343) or diverged at 2.63 s (1.07e5 N·m, seed 6262). A multiplier
    above its row's price now hands the tick to the priced solve (`qp.priced_out`): 113 and 1.8e3 N·m."""
    drag = Drag(0.75, offset, 150.0, 0.3, 1.0)
    s = execute(RunSpec(scenario="reachable", duration=3.0, payload_kg=4.0, drags=(drag,), epsilon=0.005, w1=0.01,
                        w2=w2, kp_ref=20.0, kd_ref=0.5, goal_position=goal, goal_rpy=(np.pi, 0.0, yaw)))  # fmt: skip
    assert_robust(s, passive=False)
    assert s["max_abs_tau"] <= 5e3 and s["steps_vdot_positive"] == 0


def test_a_straight_wrist_at_500_hz_stays_bounded() -> None:
    """Root cause: the null-space damping's rate d λmax(N_a M⁻¹) is ~2000 1/s with the wrist straight (q₆ ≈ 0,
    joints 5 and 7 coaxial, their counter-rotation a self-motion of ~5e-4 kg·m²), past 2/dt at 500 Hz, so
    that mode grew ×3.3 a tick, alternating. A 150 N drag on an arm carrying 2 kg held the wrist there (seed
    9494): 646 rad/s at 1.95 s. The QP lowers such rates to 1/dt (sampling.sampled_null_damping)."""
    drag = Drag(1.25, (0.2008495838614315, 0.21609916421491307, -0.05441135808179959), 150.0, 0.3, 1.0)
    spec = RunSpec(scenario="reachable", duration=2.6, payload_kg=2.0, drags=(drag,), control_rate=500.0,
                   goal_position=(0.6808798865399215, -1.1133535663154381, 0.12287086564062338),
                   goal_rpy=(np.pi, 0.0, 0.8517067190851826))  # fmt: skip
    session = spec.session()
    # The model as the MJCF: one that learns the payload (controllers/payload.py) models the wrist heavier, and its
    # rate stays below 2/dt on this run; the lowering is what this case tests.
    session.params = session.params.with_(payload_window=0.0)
    s = execute(spec, session=session)
    assert_robust(s, passive=False)
    assert s["min_sampling_margin"] < 1.0  # eq. 9 itself is unstable on this run: the QP's lowering is what holds


def test_a_push_on_a_loaded_arm_cannot_run_the_reference_away() -> None:
    """Root cause: the proposed QP's u_r, free of the reference's speed limits, followed the arm while its rows
    bound; a 60 N push on an arm carrying 4 kg (sweep seed 4242) drove the reference to 19 m/s and 1.3 m from
    the tool, whose spring then asked for 1.4e4 N·m: 206 rad/s, where the standard QP stayed at 4.7 rad/s. The
    limits are now rows of the proposed QP too."""
    push = Push(0.75, (-41.80222668345129, 37.141775782405524, -21.749996230686307), 0.2)
    spec = RunSpec(scenario="reachable", duration=3.0, payload_kg=4.0, pushes=(push,),
                   goal_position=(0.7596638602229664, 0.7274253824171075, 0.5633929234853015),
                   goal_rpy=(np.pi, 0.0, -0.753852040063077))  # fmt: skip
    s = execute(spec)
    assert_robust(s, passive=False)
    assert s["steps_vdot_positive"] == 0


@pytest.mark.parametrize("k", range(3))
def test_pushes_at_the_barrier_are_felt_and_survived(k: int) -> None:
    """Root cause: the rows did not know the push and their demands were capped in rad/s², so a push toward the
    barrier met it at 10⁴ N·m. Now the observer's estimate shifts the rows and the demands stop at the motors'
    reach: 30 N keeps μ ≥ 0.9 ε throughout, 60 N recovers."""
    for force in (30.0, 60.0):
        s = execute(RunSpec(scenario="paper", duration=3.0, pushes=(Push(1.0, tuple(force * DIRECTIONS[k]), 0.2),)))
        assert_robust(s)
        if force <= 30.0:
            assert s["min_mu_disturbed"] >= 0.9 * s["epsilon"]
        assert s["max_external_force_estimate_error"] < 0.25 * force  # the residual's O(dt) error at the step


def test_the_overhead_spring_supplies_what_the_ledger_sees() -> None:
    """Root cause of the 80 J: the rows fought a force they did not know, with torques that no step of the
    ledger's quadrature resolves. Grabbed and pulled 0.4 m sideways and down at full reach, 150 N."""
    s = execute(RunSpec(scenario="overhead", duration=4.0, drags=(Drag(1.0, (0.3, -0.2, -0.17), 150.0, 0.3, 1.5),)))
    assert_robust(s)
    assert s["min_mu_disturbed"] >= 0.9 * s["epsilon"]


@pytest.mark.parametrize("scenario, damping, friction", [("reachable", 2.0, 0.0), ("paper", 0.0, 2.0),
                                                         ("overhead", 2.0, 2.0)])  # fmt: skip
def test_the_pages_joint_damping_and_friction_keep_every_guarantee(scenario: str, damping: float,
                                                                    friction: float) -> None:  # fmt: skip
    """The `Passivity and plant` folder's damping and friction sliders at their ends (2 N·m·s/rad, 2 N·m), on RK4
    plant steps (headless runs' default), pushed at 30 N. Two root causes (main 7e1b736): RK4 took the damping
    explicitly and the wrist's damped mode left its stability region, so every run diverged within 20 ms; and the
    ledger left friction and damping out of S, so the reference walking on while friction held the arm read as
    energy created (L = 0.19 and 0.26 of the energy in play on `paper` and `overhead`)."""
    push = Push(1.0, tuple(30.0 * DIRECTIONS[2]), 0.2)
    s = execute(RunSpec(scenario=scenario, duration=2.5, joint_damping=damping, joint_friction=friction,
                        pushes=(push,)))  # fmt: skip
    assert_robust(s)
    assert s["min_mu_disturbed"] >= 0.9 * s["epsilon"] and s["steps_vdot_positive"] == 0
    assert s["max_abs_supplied_energy"] > 1.0  # the push, the friction and the damping did supply


def test_the_issues_w1_corner_is_bounded() -> None:
    """w₁ = 10³ on `paper` diverged at 0.54 s: with u_r dear the μ and V̇ rows were bought with (nearly free)
    null-space acceleration. Now the correction is priced in the inertia metric and every joint's speed is
    a barrier. (The page now stops at w₁ = 1 and w₂ ≥ 10: at this ratio the loop still creates energy, ~0.06 J; docs/guarantees.md.)"""
    s = execute(RunSpec(scenario="paper", duration=4.0, w1=1000.0))
    assert not s["diverged"] and s["qp_failures"] == 0 and s["max_joint_speed"] <= 20.0
    assert s["steps_vdot_positive"] == 0 and s["min_mu"] >= 0.98 * s["epsilon"]


@pytest.mark.parametrize("changes", [
    {"w1": 1.0, "w2": 10.0, "kp_ref": 20.0, "kd_ref": 0.5, "epsilon": 0.06},  # the page's corners
    {"w1": 0.01, "w2": 1000.0, "kp_ref": 20.0, "kd_ref": 0.5, "epsilon": 0.005},
], ids=["w1/w2=0.1 kp20 kd0.5 eps=0.06", "w1/w2=1e-5 kp20 kd0.5 eps=0.005"])  # fmt: skip
def test_slider_corners_on_paper(changes: dict) -> None:
    """A lightly damped reference PD (K_P^ref = 20, K_D^ref = 0.5) swung the joints past 50 rad/s: the reference
    now has a speed limit, and every joint's speed is a barrier."""
    s = execute(RunSpec(scenario="paper", duration=4.0, **changes))
    assert not s["diverged"] and s["qp_failures"] == 0 and s["max_joint_speed"] <= 20.0
    assert s["steps_vdot_positive"] == 0
    assert s["mu_settled_after_s"] <= 0.5  # ε above μ(q₀) = 0.039: the arm first climbs into the safe set


def test_within_the_gen3_motor_limits_a_push_is_survived() -> None:
    """With the plant's motors clamped at the Gen3's limits and the QP keeping τ inside them, a 30 N push toward
    the paper's singularity: |τ| within the limits on every step, and the rest of the criteria hold."""
    s = execute(RunSpec(scenario="paper", duration=3.0, torque_limits="gen3", qp_torque_limits=True,
                        pushes=(Push(1.0, tuple(30.0 * DIRECTIONS[0]), 0.2),)))  # fmt: skip
    assert_robust(s)
    assert s["saturated_steps"] == 0 and s["max_abs_tau"] <= 39.0 + 1e-6


# A 60 N push beyond the wrist motors (16 N·m on joint 5 against its 9): proposed reached 22.1 rad/s on main 327b92d
# where standard_qp stays at 9.4 (fresh seed 4545, one of standard_qp's 34 wins within the motors).
BEYOND_THE_WRIST = RunSpec(scenario="reachable", duration=3.0, torque_limits="gen3", qp_torque_limits=True,
                           goal_position=(1.315194836230802, 0.8080934521382359, 0.19197658867097064),
                           goal_rpy=(np.pi, 0.0, -1.0443224904544102),
                           pushes=(Push(0.75, (52.479320795658744, -2.2223854781026855, 28.999687784751377), 0.2),))


def test_where_the_rows_conflict_the_arm_moves_as_the_standard_qp_moves_it_and_u_r_keeps_vdot() -> None:
    """Root cause: where the motors cannot meet every row, one soft solve over (q̈, u_r) priced the rows in a
    metric shaped by u_r's block, and gave up other joints' speed rows than the standard QP. On every tick of the
    push whose problem has no exact solution, `proposed` now decides q̈ as `standard_qp` would at the same state,
    and its u_r keeps the model's V̇ ≤ 0 at that q̈: within the reference's speed limits as the second stage
    decides it, then moved toward u* where the period would create energy (`period_share`), which keeps V̇'s sign."""
    session = BEYOND_THE_WRIST.session()
    proposed, standard = session.controller("proposed"), session.controller("standard_qp")
    conflicted = shared = 0

    def check(tick) -> None:
        nonlocal conflicted, shared
        if not 0.75 <= tick.t <= 0.95:
            return
        u_nom = reference_input(tick.reference, tick.goal, tick.params)
        tau_ext = tick.tau_ext_estimate
        w, _, _, vdot, _, rows, *_ = proposed.problem(tick.terms, tick.reference, u_nom, tick.params, tau_ext)
        if proposed.solver.solve_least_squares(w).status != "primal_infeasible":
            return
        conflicted += 1
        mine = proposed.step(tick.terms, tick.reference, u_nom, tick.params, tau_ext)
        theirs = standard.step(tick.terms, tick.reference, u_nom, tick.params, tau_ext)
        assert mine.relaxed and not mine.fallback
        np.testing.assert_allclose(mine.qdd, theirs.qdd, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(theirs.qdd).max()))
        assert mine.Vdot <= 1e-9 * (1.0 + abs(tick.command.V))
        staged = proposed._conflicted(tick.terms, tick.reference, u_nom, tick.params, tau_ext, vdot, rows,
                                      w.h.shape[0]).x[7:]  # fmt: skip
        speed, rate = np.linalg.norm(tick.reference.xi[:3]), np.linalg.norm(tick.reference.xi[3:])
        gain, params = tick.params.ref_speed_gain, tick.params
        assert tick.reference.xi[:3] @ staged[:3] <= 0.5 * gain * (params.ref_max_speed**2 - speed**2) + 1e-9
        assert tick.reference.xi[3:] @ staged[3:] <= 0.5 * gain * (params.ref_max_rate**2 - rate**2) + 1e-9
        shared += not np.array_equal(staged, mine.u_r)

    execute(BEYOND_THE_WRIST, session=session, on_tick=check)
    assert conflicted >= 20  # the push keeps the rows in conflict for tens of ticks
    assert 0 < shared < conflicted


def test_a_push_beyond_the_wrist_motors_is_survived_where_the_standard_qp_survives_it() -> None:
    """The same case closed loop: every joint within 20 rad/s, μ back at once, V̇ ≤ 0 on every step and τ within
    the motors (22.1 rad/s before the two-stage fallback)."""
    s = execute(BEYOND_THE_WRIST)
    assert_robust(s)
    assert s["relaxed_steps"] > 0 and s["steps_vdot_positive"] == 0 and s["saturated_steps"] == 0


# Within the motors, runs where the period after a reference jump created energy (main 5c1c5ad: L up to 2.9× the energy
# in play in one tick, with V̇ ≤ 0 at every sample): a 60 N push with the page's damping and friction at their ends
# (sweep seed 8989), a 150 N drag alone (seed 3434), a 60 N push during a 150 N drag on the Panda (seed 3535).
PERIOD_CASES = {
    "push": RunSpec(scenario="reachable", duration=0.85, torque_limits="gen3", qp_torque_limits=True,
                    joint_damping=2.0, joint_friction=2.0,
                    goal_position=(-0.7057437341618731, 0.4035266577971024, 0.15733133056784937),
                    goal_rpy=(np.pi, 0.0, 1.2875596424957934),
                    pushes=(Push(0.75, (35.414094101630944, -43.16292191937887, 21.97280387985183), 0.2),)),
    "drag": RunSpec(scenario="reachable", duration=1.6, torque_limits="gen3", qp_torque_limits=True,
                    goal_position=(-0.32836947121344506, -0.2664337183968184, 0.9747729734000583),
                    goal_rpy=(np.pi, 0.0, 1.305792163243873),
                    drags=(Drag(0.75, (-0.06505689811170787, -0.23793678684196193, 0.17074450349983641), 150.0, 0.3,
                                1.0),)),
    "panda": RunSpec(scenario="reachable", robot="panda", duration=1.25, torque_limits="panda", qp_torque_limits=True,
                     joint_damping=2.0, goal_position=(-1.4813230874870185, -0.17703841663707484, 0.3642563989816545),
                     goal_rpy=(np.pi, 0.0, -0.9143282590498183),
                     pushes=(Push(0.75, (-55.92516608190538, -8.781340641347981, -19.881243805454172), 0.2),),
                     drags=(Drag(0.75, (-0.19257402168048454, -0.07570811935583323, -0.21721769457713888), 150.0,
                                 0.3, 1.0),)),
}  # fmt: skip


@pytest.mark.parametrize("case", PERIOD_CASES)
def test_a_reference_jump_under_a_disturbance_creates_no_energy_over_its_period(case: str) -> None:
    """Root cause: V̇ ≤ 0 at the sample is linear in u_r, and where its row met the reference's speed rows far away
    (the reference outside its speed limits, the two nearly opposed) or under a strong external torque, u_r jumped
    by 10³–10⁵ m/s² or rad/s² for one tick. Over that period x̃̇ followed the plant's acceleration, not the model's
    the row had seen, and V rose by tens of joules that no port supplied (L 2.93, 0.42 and 0.50 × the energy in play
    in these three runs). u_r now moves toward u*, where V̇'s gradient vanishes, by the share that keeps the period's
    predicted created energy at zero (`period_share`): L ≤ 1 % of the energy in play, V̇ ≤ 0 on every step."""
    s = execute(PERIOD_CASES[case])
    assert s["max_passivity_margin_rel"] <= 1e-2 and s["steps_vdot_positive"] == 0
    assert not s["diverged"] and s["qp_failures"] == 0 and s["saturated_steps"] == 0


def test_within_the_motors_tau_never_leaves_their_box() -> None:
    """The QP meets its torque rows to its solvers' tolerance, and the plant clips what is over (sweep seed 6262:
    4e-8 N·m over joint 2's 39 at 0.89 s of this 60 N push beyond the motors, one saturated step). τ is clipped to
    the box, so |τ| ≤ τ_max holds to the bit and no step saturates."""
    spec = RunSpec(scenario="reachable", duration=1.0, torque_limits="gen3", qp_torque_limits=True,
                   goal_position=(1.0238066799465455, 0.08909983226679469, 0.9545903089725816),
                   goal_rpy=(np.pi, 0.0, 0.35891146219360914),
                   pushes=(Push(0.75, (18.44234942953164, 8.250267802630615, 56.49613109500447), 0.2),))  # fmt: skip
    s = execute(spec)
    assert s["saturated_steps"] == 0 and s["max_abs_tau"] <= 39.0 and s["qp_failures"] == 0
