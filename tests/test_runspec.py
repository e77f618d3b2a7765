"""RunSpec and `run --push`: pushes start on the right tick of the real simulation, specs round-trip
through the `run` command line, and keys are stable."""

from __future__ import annotations

import numpy as np
import pytest

from app.cli import build_parser, main, run_spec
from app.studies.experiment import Push
from app.studies.runspec import RunSpec, SpecError, execute


def tool_positions(spec: RunSpec) -> tuple[np.ndarray, np.ndarray, dict]:
    """(tick start times, tool position at the start of each tick, summary) of a real run of `spec`."""
    times, positions = [], []

    def on_tick(tick) -> None:
        times.append(tick.t)
        positions.append(tick.tool_p.copy())

    summary = execute(spec, on_tick=on_tick)
    return np.array(times), np.array(positions), summary


def first_difference(a: np.ndarray, b: np.ndarray) -> int:
    differs = np.any(a != b, axis=1)
    return int(np.argmax(differs)) if differs.any() else -1


def test_push_starts_on_its_tick_and_ends_after_its_duration() -> None:
    base = RunSpec(controller="proposed", scenario="reachable", duration=0.4)
    t, calm, calm_summary = tool_positions(base)
    _, short, short_summary = tool_positions(RunSpec(**{**base.__dict__, "pushes": (Push(0.1, (0.0, 0.0, 30.0), 0.05),)}))
    _, long, _ = tool_positions(RunSpec(**{**base.__dict__, "pushes": (Push(0.1, (0.0, 0.0, 30.0), 0.1),)}))
    # The push acts during the tick that starts at 0.1 s: the state at the start of that tick is untouched, the
    # next one has moved.
    assert first_difference(calm, short) == 101 and t[101] == pytest.approx(0.101)
    # Same push, held 0.05 s longer: identical until the shorter one ends.
    assert 150 <= first_difference(short, long) <= 152
    assert np.linalg.norm(short[200] - calm[200]) > 1e-3  # the tool really moved
    assert calm_summary["pushes"] == []
    assert short_summary["pushes"] == [{"t_s": 0.1, "force_n": [0.0, 0.0, 30.0], "duration_s": 0.05,
                                        "started_at_s": pytest.approx(0.1)}]  # fmt: skip
    assert short_summary["v_end"] != calm_summary["v_end"]


def test_run_options_round_trip_through_argv() -> None:
    spec = RunSpec(controller="standard_qp", scenario="reachable", goal_position=(0.1 / 3, 0.4, 0.35),
                   goal_rpy=(np.pi, 0.0, 1 / 7), epsilon=0.02, w1=2.0, w2=5.0, duration=0.3, control_rate=500.0,
                   sim_dt=0.0005, pushes=(Push(0.05, (1.0, -2.0, 3.0), 0.1), Push(0.2, (0.0, 0.0, 1 / 3))))  # fmt: skip
    args = build_parser().parse_args(spec.argv())
    assert run_spec(args) == spec and run_spec(args).key() == spec.key()
    assert RunSpec.from_dict(spec.to_dict()) == spec


def test_key_is_stable_and_ignores_defaults() -> None:
    assert RunSpec().key() == RunSpec(epsilon=0.03, duration=10.0).key()
    assert RunSpec(epsilon=0.02).key() != RunSpec(epsilon=0.021).key()
    # Pinned: a changed hash scheme would orphan every existing sweep directory's rows. Those rows ran Euler plant
    # steps, the default then: their keys stay theirs, and the RK4 default's runs get keys of their own.
    euler = "euler"
    assert RunSpec(controller="proposed", epsilon=0.02, integrator=euler).key() == "5c4591f518c496f4"
    assert RunSpec(controller="damped_ls", scenario="reachable", goal_position=(0.3, 0.4, 0.5),
                   integrator=euler).key() == "9a75f44c44e05779"  # fmt: skip
    assert RunSpec(epsilon=0.02).key() not in ("5c4591f518c496f4", RunSpec(epsilon=0.02, integrator=euler).key())


@pytest.mark.parametrize(
    "changes, option",
    [({"controller": "pid"}, "--controller"), ({"epsilon": 0.0}, "--epsilon"), ({"duration": -1.0}, "--duration"),
     ({"goal_position": (0.0, float("nan"), 0.0)}, "--goal"), ({"control_rate": 1e7}, "--control-rate/--sim-dt"),
     ({"pushes": (Push(20.0, (0.0, 0.0, 1.0)),)}, "--push")],
)  # fmt: skip
def test_invalid_specs_name_their_option(changes: dict, option: str) -> None:
    with pytest.raises(SpecError) as err:
        RunSpec(**changes)
    assert err.value.option == option


@pytest.mark.parametrize(
    "push",
    [["0.1", "0", "0"], ["0.1", "0", "0", "1", "0.2", "9"], ["-0.1", "0", "0", "1"], ["0.001", "0", "0", "1", "0"],
     ["0.5", "0", "0", "1"], ["0.001", "0", "0", "1", "inf"], ["0.001", "0", "0", "1", "0.1", "--push", "0.05", "1", "0", "0"]],
)  # fmt: skip
def test_bad_push_exits_2_with_one_line(push: list[str], capsys: pytest.CaptureFixture) -> None:
    assert main(["run", "--duration", "0.01", "--push", *push]) == 2  # 0.5: after the run; last: overlapping
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--push" in err and "Traceback" not in err
