"""`passivity-cbf run` from the command line: bad input (through its `main`, in this process), and divergence,
summaries and recordings (through the real command)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from app.cli import main


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=Path(__file__).resolve().parent.parent)  # fmt: skip


def usage_error(capsys: pytest.CaptureFixture, *argv: str) -> str:
    """The one stderr line of the command `argv`, which must exit with code 2. Run through `main` in this process
    (the command's exit code is what `main` returns, checked through a real process once below), so that each bad
    input does not cost an interpreter start."""
    assert main(list(argv)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "args, option",
    [
        (["--controller", "pid"], "--controller"),
        (["--scenario", "moon"], "--scenario"),
        (["--epsilon", "0"], "--epsilon"),
        (["--epsilon", "-0.1"], "--epsilon"),
        (["--epsilon", "nan"], "--epsilon"),
        (["--w1", "-1"], "--w1"),
        (["--w2", "inf"], "--w2"),
        (["--goal", "0.2", "nan", "0.5"], "--goal"),
        (["--goal-rpy", "0", "0"], "--goal-rpy"),
        (["--duration", "0"], "--duration"),
        (["--duration", "-3"], "--duration"),
        (["--control-rate", "0"], "--control-rate"),
        (["--control-rate", "1e-6"], "--control-rate"),
        (["--control-rate", "1e7"], "--control-rate"),
        (["--sim-dt", "1e-12"], "--sim-dt"),
        (["--summary", "/nonexistent-dir/summary.json"], "--summary"),
        (["--record", "/nonexistent-dir/run.rrd"], "--record"),
        (["--summary", "/tmp"], "--summary"),
        (["--push", "0.1", "0", "x", "1"], "--push"),  # the other --push cases run in-process in test_runspec
        (["--compare", "--controller", "proposed"], "--compare"),
    ],
)
def test_bad_input_exits_2_with_one_line(args: list[str], option: str, capsys: pytest.CaptureFixture) -> None:
    duration = [] if "--duration" in args else ["--duration", "0.01"]
    assert option in usage_error(capsys, "run", *duration, *args)


def test_the_command_exits_2_with_one_line_and_no_traceback() -> None:
    result = cli("run", "--epsilon", "0")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--epsilon" in lines[0] and "Traceback" not in result.stderr, result.stderr


def test_diverging_run_writes_its_summary_and_exits_0(tmp_path: Path) -> None:
    summary, record = tmp_path / "s.json", tmp_path / "r.rrd"
    result = cli("run", "--controller", "unconstrained", "--duration", "2", "--summary", str(summary),
                 "--record", str(record))  # fmt: skip
    assert result.returncode == 0, result.stderr
    s = json.loads(summary.read_text())
    assert s["diverged"] is True and 0.3 < s["diverged_at_s"] < 2.0
    assert "DIVERGED" in result.stdout
    assert scalar_series(record)["plots/mu"].size == s["steps"]


def test_summary_has_every_contract_field(tmp_path: Path) -> None:
    summary = tmp_path / "s.json"
    result = cli("run", "--scenario", "reachable", "--duration", "0.2", "--goal", "0.3", "0.4", "0.35",
                 "--goal-rpy", "3.14159", "0", "1.5708", "--epsilon", "0.02", "--summary", str(summary),
                 "--push", "0.05", "0", "0", "20", "0.05", "--push", "0.1", "-5", "0", "0")  # fmt: skip
    assert result.returncode == 0, result.stderr
    s = json.loads(summary.read_text())
    fields = ("controller scenario duration_s control_rate_hz steps epsilon min_mu steps_mu_below_eps max_vdot "
              "steps_vdot_positive max_v_increase v_start v_end qp_failures fallback_steps max_abs_tau "
              "final_goal_position_error_m final_reference_position_error_m diverged diverged_at_s "
              "joint_limit_steps max_reference_gap_m").split()  # fmt: skip
    assert set(fields) <= set(s)
    assert set(s["step_time_us"]) == {"median", "p99", "max"}
    assert s["controller"] == "proposed" and s["scenario"] == "reachable" and s["steps"] == 200
    assert s["epsilon"] == 0.02 and s["goal_position_m"] == [0.3, 0.4, 0.35]
    assert s["diverged"] is False and s["diverged_at_s"] is None
    assert s["pushes"] == [
        {"t_s": 0.05, "force_n": [0.0, 0.0, 20.0], "duration_s": 0.05, "started_at_s": pytest.approx(0.05)},
        {"t_s": 0.1, "force_n": [-5.0, 0.0, 0.0], "duration_s": 0.2, "started_at_s": pytest.approx(0.1)},
    ]
    assert "proposed on reachable" in result.stdout and "push [0.0, 0.0, 20.0] N at 0.05 s" in result.stdout


def scalar_series(path: Path) -> dict[str, np.ndarray]:
    """Every scalar series in an .rrd, by entity path, read back with rerun's own reader."""
    series: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names and "sim_time" in batch.schema.names:
            values = batch.column("Scalars:scalars").to_pylist()
            series.setdefault(chunk.entity_path.lstrip("/"), []).extend(values)
    return {k: np.array(v, dtype=float) for k, v in series.items()}


def test_recording_has_one_sample_per_step(tmp_path: Path) -> None:
    record = tmp_path / "run.rrd"
    result = cli("run", "--duration", "0.5", "--record", str(record), "--quiet")
    assert result.returncode == 0, result.stderr
    series = scalar_series(record)
    for path in ("plots/V", "plots/Vdot", "plots/mu", "plots/epsilon"):
        assert series[path].shape == (500, 1)
    assert series["plots/tau"].shape == (500, 7)
    mu = series["plots/mu"][:, 0]
    assert mu.min() >= 0.03 * 0.98 and mu[0] == pytest.approx(0.0391, abs=1e-4)
    assert np.all(series["plots/epsilon"] == 0.03)
    assert series["plots/V"][0, 0] == pytest.approx(0.0389, abs=1e-4) and series["plots/V"][-1, 0] < 0.0389
