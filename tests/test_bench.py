"""`passivity-cbf bench` in a tiny configuration: its JSON fields are all there and every ratio is finite.
No timing thresholds here (shared, noisy machines): the targets are shown by the bench command itself."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

from controllers import CONTROLLER_NAMES

STATS = {"median", "p90", "p99", "max"}
PHASES = {"terms", "observer", "qp_build", "qp_solve", "rest"}


def test_bench_json_fields(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "bench", "--states", "12", "--repeat", "1", "--closed-loop-s", "0.05",
         "--sweep-runs", "4", "--sweep-run-s", "0.1", "--json", str(out)],
        capture_output=True, text=True, timeout=600, cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    r = json.loads(out.read_text())
    assert r["states"]["count"] == 12 and 0 <= r["states"]["cbf_active"] <= 12
    assert r["machine"]["cpu_model"] and r["machine"]["cpu_model"] in result.stdout  # figures quote their host
    assert set(r["floor"]["pinocchio_us"]) == STATS and set(r["floor"]["piqp_us"]) == STATS
    assert r["floor"]["median_sum_us"] > 0
    assert set(r["controllers"]) == set(CONTROLLER_NAMES)
    for name, c in r["controllers"].items():
        assert set(c["step_us"]) == STATS and set(c["phases_us"]) == PHASES, name
        assert math.isfinite(c["ratio_to_floor"]) and c["ratio_to_floor"] > 0
        assert c["step_us"]["median"] <= c["step_us"]["p99"] <= c["step_us"]["max"]
    for name in ("standard_qp", "proposed"):  # the build's one compiled call also projects; piqp is the solve's
        assert r["controllers"][name]["phases_us"]["qp_build"]["median"] > 0
    cl = r["closed_loop"]
    for key in ("sim_s_per_wall_s", "sim_s_per_wall_s_recording"):
        runs = cl[key + "_runs"]
        assert len(runs) == 3 and all(math.isfinite(x) and x > 0 for x in runs)
        assert cl[key] == sorted(runs)[1]  # the median of the runs, which the table quotes with their range
        assert f"{cl[key]:.1f} " in result.stdout and f"({min(runs):.1f}–{max(runs):.1f})" in result.stdout
    sw = r["sweep"]
    assert {"workers", "runs_per_s_1", "runs_per_s_n", "parallel_efficiency"} <= set(sw) and sw["runs"] == 4
    assert sw["workers"] == os.cpu_count() and sw["runs_per_s_1"] > 0 and sw["runs_per_s_n"] > 0
    assert sw["parallel_efficiency"] == sw["runs_per_s_n"] / (sw["workers"] * sw["runs_per_s_1"])
    assert 0 < sw["machine_parallel_efficiency"] < 1.5
    assert "proposed" in result.stdout and "floor" in result.stdout and "parallel efficiency" in result.stdout


def test_bench_rejects_bad_input() -> None:
    result = subprocess.run([sys.executable, "-m", "app.cli", "bench", "--states", "0"], capture_output=True,
                            text=True, timeout=120, cwd=Path(__file__).resolve().parent.parent)  # fmt: skip
    assert result.returncode == 2 and "--states" in result.stderr and len(result.stderr.strip().splitlines()) == 1
