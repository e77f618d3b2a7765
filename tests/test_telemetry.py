"""Telemetry's columns: what a recording holds is what each tick said, read back from a real `.rrd`."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from app import telemetry
from app.world.robots import get_scenario
from app.world.session import Session
from controllers.observer import tool_force


def recorded(path: Path, prefix: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar series under `prefix` in an .rrd: entity path → (times on the timeline in s, values (k, width))."""
    series: dict[str, tuple[list, list]] = {}
    for chunk in RrdReader(str(path)).stream():
        entity = str(chunk.entity_path).lstrip("/")
        batch = chunk.to_record_batch()
        if not entity.startswith(prefix) or "Scalars:scalars" not in batch.schema.names:
            continue
        times, values = series.setdefault(entity.removeprefix(prefix), ([], []))
        times += batch.column(telemetry.TIMELINE).to_pylist()
        values += batch.column("Scalars:scalars").to_pylist()
    return {path: (np.array([t / timedelta(seconds=1) for t in times]), np.array(values, dtype=float))
            for path, (times, values) in series.items()}  # fmt: skip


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
    series = recorded(path, prefix)
    assert sorted(series) == sorted(expected)
    for entity, values in expected.items():
        times, got = series[entity]
        np.testing.assert_allclose(times, [10.0 + t.t for t in kept], rtol=0, atol=1e-9, err_msg=entity)
        want = np.array(values, dtype=float).reshape(len(kept), -1)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=entity)
    force = series["plots/external_force"][1]
    assert np.abs(force).max() > 5.0  # the push is seen, so the force column was not trivially zero
    assert np.all(force[3] == 0.0)  # tick 6 (kept as the 4th) had no estimate
    np.testing.assert_allclose(force[5], tool_force(kept[5].terms, kept[5].tau_ext_estimate), rtol=1e-12)
