"""Telemetry's columns: what a recording holds is what each tick said, read back from a real `.rrd`."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from app import telemetry
from app.world.robots import get_scenario
from app.world.session import Session, Tick
from controllers import Terms
from controllers.observer import tool_force
from controllers.robot import TermsLayout


def recorded_rows(path: Path, entity: str) -> tuple[np.ndarray, list[list[float]]]:
    """One scalar series of an .rrd, read back with Rerun's own reader: its times on the timeline (s) and its rows
    (as lists: an arm switched within the recording changes their length)."""
    times, rows = [], []
    for chunk in RrdReader(str(path)).stream():
        if str(chunk.entity_path).lstrip("/") == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            times += [t / timedelta(seconds=1) for t in batch.column(telemetry.TIMELINE).to_pylist()]
            rows += batch.column("Scalars:scalars").to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [rows[i] for i in order]


def entities(path: Path, prefix: str) -> set[str]:
    """The scalar entity paths under `prefix` in an .rrd, the prefix removed."""
    found = set()
    for chunk in RrdReader(str(path)).stream():
        entity = str(chunk.entity_path).lstrip("/")
        if entity.startswith(prefix) and "Scalars:scalars" in chunk.to_record_batch().schema.names:
            found.add(entity.removeprefix(prefix))
    return found


def test_a_recording_holds_each_ticks_values(tmp_path: Path) -> None:
    """Decimated, in blocks that are not a multiple of the column batch, with a push (the observer's estimate and
    its tool force non-zero) and one tick without an estimate: every series equals the ticks' own fields."""
    session = Session(get_scenario("reachable"), controller_name="proposed")
    session.request(push=np.array([0.0, 25.0, -10.0]), push_duration=0.1)
    ticks = [session.tick() for _ in range(5 * telemetry.BATCH + 23)]
    ticks[6] = ticks[6]._replace(tau_ext_estimate=None)
    path, prefix = tmp_path / "t.rrd", telemetry.compare_prefix("proposed")
    rec = telemetry.file_recording(path, compare=["proposed"])
    buffer = telemetry.TickBuffer(block=telemetry.BATCH + 13, every=2, prefix=prefix)
    epsilon = [0.03 + 1e-4 * i for i in range(len(ticks))]
    for tick, eps in zip(ticks, epsilon):
        if buffer.add(tick, eps, t=10.0 + tick.t):
            buffer.flush([rec])
    buffer.flush([rec])
    rec.flush()
    rec.disconnect()

    kept, eps = ticks[::2], epsilon[::2]
    zeros = np.zeros(7)
    expected = {
        "plots/V": [t.command.V for t in kept], "plots/Vdot": [t.command.Vdot for t in kept],
        "plots/mu": [t.command.mu for t in kept], "plots/epsilon": eps, "plots/tau": [t.command.tau for t in kept],
        "plots/supplied_energy": [t.supplied_energy for t in kept],
        "plots/passivity_margin": [t.passivity_margin for t in kept],
        "plots/external_force": [t.external_force_estimate for t in kept],
        "plots/external_torque": [zeros if t.tau_ext_estimate is None else t.tau_ext_estimate for t in kept],
        "timing/step_us": [t.step_time_s * 1e6 for t in kept],
        "timing/solve_us": [t.command.solve_time_s * 1e6 for t in kept],
        "pose/tool": [t.tool_p for t in kept], "pose/reference": [t.reference.p for t in kept],
        "pose/goal": [t.goal.p for t in kept],
    }  # fmt: skip
    assert entities(path, prefix) == set(expected)
    series = {entity: recorded_rows(path, prefix + entity) for entity in expected}
    for entity, values in expected.items():
        times, got = series[entity][0], np.array(series[entity][1], dtype=float)
        np.testing.assert_allclose(times, [10.0 + t.t for t in kept], rtol=0, atol=1e-9, err_msg=entity)
        want = np.array(values, dtype=float).reshape(len(kept), -1)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=entity)
    force = np.array(series["plots/external_force"][1])
    assert np.abs(force).max() > 5.0  # the push is seen, so the force column was not trivially zero
    assert np.all(force[3] == 0.0)  # tick 6 (kept as the 4th) had no estimate
    np.testing.assert_allclose(force[5], tool_force(kept[5].terms, kept[5].tau_ext_estimate), rtol=1e-12)



def test_a_robot_switch_within_a_block_keeps_each_arms_width(tmp_path: Path) -> None:
    """The web app's robot switch hands one buffer ticks of another arm. Ticks of a two-joint arm (the Gen3's ticks
    with a two-joint `Terms` buffer, torque and estimate in their place) between the Gen3's, within one block and one
    column batch, come back with their own widths, values and times."""
    session = Session(get_scenario("reachable"), controller_name="unconstrained")
    layout = TermsLayout(2)
    terms = Terms(np.linspace(-1.0, 1.0, layout.size), layout)

    def two_joint(tick: Tick, i: int) -> Tick:
        return tick._replace(terms=terms, command=tick.command._replace(tau=np.array([1.0, -2.0 * i])),
                             tau_ext_estimate=np.array([0.5, 0.25 * i]))  # fmt: skip

    ticks = [session.tick() for _ in range(30)]
    ticks += [two_joint(session.tick(), i) for i in range(12)] + [session.tick() for _ in range(5)]
    path = tmp_path / "t.rrd"
    rec = telemetry.file_recording(path)
    buffer = telemetry.TickBuffer(block=1000)
    for i, tick in enumerate(ticks):
        buffer.add(tick, 0.03, t=1e-3 * i)
    buffer.flush([rec])
    rec.flush()
    rec.disconnect()
    widths = [7] * 30 + [2] * 12 + [7] * 5
    for entity, value in (("plots/tau", lambda t: t.command.tau), ("plots/external_torque", lambda t: t.tau_ext_estimate),
                          ("plots/external_force", lambda t: t.external_force_estimate)):  # fmt: skip
        times, rows = recorded_rows(path, entity)
        np.testing.assert_allclose(times, 1e-3 * np.arange(len(ticks)), atol=1e-9, err_msg=entity)
        assert [len(row) for row in rows] == (widths if entity != "plots/external_force" else [3] * len(ticks))
        for row, tick in zip(rows, ticks):
            np.testing.assert_allclose(row, value(tick), rtol=1e-12, atol=1e-15, err_msg=entity)
