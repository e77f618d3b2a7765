"""The payload estimate (controllers/payload.py) against MuJoCo's own payload: the model that carries one, what the
estimate reads from a loaded arm and what it never reads from a push or a drag (the observer's hand-over:
test_observer.py)."""

from __future__ import annotations

import numpy as np
import pytest

from app.studies.experiment import Drag, Push
from app.studies.runspec import RunSpec, execute
from app.world.plant import PlantOptions
from app.world.sim import Sim
from controllers import RobotModel
from controllers.payload import QUANTUM, SHARE, carried_payload
from tests.gen3 import ROBOT_XML, SCENE_XML

from .conftest import random_states
from .test_model import mujoco_quantities


def test_the_model_carrying_a_payload_is_mujocos_plant_carrying_it() -> None:
    """`set_payload(m)` against MuJoCo's plant with the same point mass at the tool site (plant.py): M and C v + g
    agree to 1e-9 relative at random states; `set_payload(0)` gives the MJCF's model back bit for bit."""
    robot = RobotModel.from_mjcf(ROBOT_XML)  # its own: the session fixture must stay the MJCF's
    sim = Sim(robot.joint_names, SCENE_XML, plant=PlantOptions(payload_kg=2.5))
    states = random_states(5, seed=7)
    before = [robot.terms(q, v).packed.copy() for q, v in states]
    robot.set_payload(2.5)
    for q, v in states:
        t = robot.terms(q, v)
        M, bias, *_ = mujoco_quantities(sim, q, v)
        assert np.linalg.norm(t.M - M) <= 1e-9 * np.linalg.norm(M)
        assert np.linalg.norm(t.nle - bias) <= 1e-9 * np.linalg.norm(bias)
    robot.set_payload(0.0)
    for (q, v), packed in zip(states, before):
        assert np.array_equal(robot.terms(q, v).packed, packed)


def test_the_model_takes_on_a_share_in_steps_and_lets_go_a_step_late() -> None:
    assert carried_payload(4.0, 0.0) == QUANTUM * np.floor(SHARE * 4.0 / QUANTUM)
    assert carried_payload(0.2, 0.0) == 0.0  # below one step: nothing
    held = carried_payload(2.0, 0.0)
    assert carried_payload(2.0 - 0.9 * QUANTUM / SHARE, held) == held  # within a step below: kept
    assert carried_payload(2.0 - 1.5 * QUANTUM / SHARE, held) < held
    assert carried_payload(-1.0, held) == 0.0


def test_a_payload_the_model_lacks_is_learnt_from_below() -> None:
    """4 kg that only the plant carries, the arm moving to a goal: m̂ reaches 2 kg within 0.5 s and never exceeds
    the payload by more than 5 %, and the model never carries more than SHARE of it."""
    spec = RunSpec(scenario="reachable", duration=1.5, payload_kg=4.0,
                   goal_position=(0.451, -0.558, 1.333), goal_rpy=(np.pi, 0.0, -0.404))  # fmt: skip
    session = spec.session()
    estimates, carried = [], []

    def on_tick(tick) -> None:
        estimates.append(session.payload.mass)
        carried.append(session.robot.payload)

    s = execute(spec, session=session, on_tick=on_tick)
    assert not s["diverged"]
    assert max(estimates[:500]) >= 2.0
    assert max(estimates) <= 1.05 * 4.0
    assert 0.0 < max(carried) <= SHARE * 4.0


PUSHES = [Push(0.5, tuple(60.0 * np.array(d) / np.linalg.norm(d)), 0.2) for d in ((0.3, -0.8, -0.5), (-0.6, 0.1, 0.8))]
DRAG = Drag(0.5, (0.2, 0.1, -0.25), 150.0, 0.3, 1.0)


@pytest.mark.parametrize("disturbance", [{"pushes": (PUSHES[0],)}, {"pushes": (PUSHES[1],)}, {"drags": (DRAG,)},
                                         {"pushes": (PUSHES[0],), "control_rate": 250.0}])  # fmt: skip
def test_pushes_and_drags_are_never_read_as_a_payload(disturbance: dict) -> None:
    """Without a payload, 60 N pushes (also at 250 Hz, where a push's onset fills a whole period) and a 150 N drag
    leave m̂ below 0.05 kg and the model carrying nothing: the run is the one with the estimate switched off, to
    the bit (a model made 1 kg heavier than the plant sent 13 of 100 drags into divergence: payload.py)."""
    spec = RunSpec(scenario="reachable", duration=2.0, goal_position=(0.5, 0.3, 0.6), **disturbance)
    runs = []
    for window in (2.0, 0.0):
        session = spec.session()
        session.params = session.params.with_(payload_window=window)
        trace: list[np.ndarray] = []
        worst = [0.0]

        def on_tick(tick, session=session, trace=trace, worst=worst) -> None:
            trace.append(tick.command.tau)
            worst[0] = max(worst[0], session.payload.mass, session.robot.payload)

        execute(spec, session=session, on_tick=on_tick)
        runs.append((np.array(trace), worst[0]))
    (learning, worst), (off, _) = runs
    assert worst < 0.05
    assert np.array_equal(learning, off)


def test_a_controller_that_does_not_learn_runs_on_the_mjcf_and_the_estimate_resumes_after_it() -> None:
    """A loaded arm switched live from `proposed` to `unconstrained` and back: while `unconstrained` runs the model
    is the MJCF's, and back under `proposed` the model carries at once what was learnt before the switch, the
    estimate never above the payload by more than 5 %."""
    spec = RunSpec(scenario="reachable", duration=1.0, payload_kg=3.0, goal_position=(0.45, -0.35, 0.55))
    session = spec.session()
    estimates: list[float] = []
    for k in range(1500):
        if k in (600, 700):
            session.request(controller="unconstrained" if k == 600 else "proposed")
        tick = session.tick()
        assert not tick.diverged
        estimates.append(session.payload.mass)
        if k == 650:
            assert session.robot.payload == 0.0 and session.payload.mass > 1.5
        if k == 701:
            assert session.robot.payload >= 1.0
    assert max(estimates) <= 1.05 * 3.0

