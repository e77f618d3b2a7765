"""The paper's table (DESIGN §6), end to end: 10 s of the `paper` scenario at 1 kHz, one test per row."""

from __future__ import annotations

import pytest

from app.studies import experiment
from app.world.robots import get_scenario
from app.world.session import Session

pytestmark = pytest.mark.slow


def run(controller: str, scenario: str = "paper", duration: float = 10.0) -> dict:
    session = Session(get_scenario(scenario), controller_name=controller)
    summary = experiment.run(session, duration)
    assert summary["steps"] >= 1 and summary["v_start"] is not None  # every run ends with its summary
    if summary["diverged"]:
        assert summary["diverged_at_s"] is not None and 0 < summary["diverged_at_s"] < duration
    else:
        assert summary["diverged_at_s"] is None and summary["steps"] == round(duration * 1000)
    return summary


def test_unconstrained_drives_mu_below_epsilon() -> None:
    s = run("unconstrained")
    assert s["min_mu"] < s["epsilon"]
    assert s["steps_vdot_positive"] == 0  # V̇ = −x̃̇ᵀK_D x̃̇ by construction ...
    assert s["diverged"]  # ... until τ blows up near the singularity


def test_damped_ls_loses_passivity() -> None:
    s = run("damped_ls")
    assert s["min_mu"] < s["epsilon"]
    assert s["steps_vdot_positive"] > 0 and s["max_vdot"] > 1e-6
    assert s["diverged"]


def test_standard_qp_loses_passivity() -> None:
    s = run("standard_qp")
    assert s["steps_vdot_positive"] > 0 and s["max_vdot"] > 1e-6
    assert s["min_mu"] >= 0.98 * s["epsilon"]  # μ ≥ ε holds (to the proposed test's tolerance: sampled data) ...
    assert s["v_end"] > 10 * s["v_start"]  # ... while the energy it injects builds up (V grows ~140-fold)


def test_proposed_keeps_both_guarantees() -> None:
    s = run("proposed")
    assert not s["diverged"]
    assert s["min_mu"] >= 0.98 * s["epsilon"]
    assert s["max_vdot"] <= 1e-6 and s["steps_vdot_positive"] == 0
    assert s["qp_failures"] == 0 and s["fallback_steps"] == 0
    assert s["joint_limit_steps"] == 0  # no force outside the model acted, so the V̇ reported is the plant's
    assert s["max_v_increase"] <= 1e-3 * s["v_start"]
    assert s["v_end"] < s["v_start"]


def test_proposed_reaches_a_reachable_goal() -> None:
    s = run("proposed", scenario="reachable")
    assert not s["diverged"] and s["qp_failures"] == 0
    assert s["final_goal_position_error_m"] < 0.01
