"""Compare mode, headless: `run --compare` equals four single runs, and `paper --out DIR` writes figures, table
and recording that hold the four controllers' traces (read back: PNG pixels, SVG text, the .rrd's chunks)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from app.studies.compare import paper_table, run_compare
from app.palette import CONTROLLER_COLORS
from app.studies.runspec import RunSpec, execute
from controllers import CONTROLLER_NAMES

from .test_cli import cli, scalar_series, usage_error

TIMING = {"wall_time_s", "step_time_us"}  # wall-clock figures: the only fields two identical runs may differ in


def test_compare_equals_four_single_runs() -> None:
    spec = RunSpec(scenario="paper", duration=0.8)  # unconstrained diverges at 0.61 s: one ends early
    result = run_compare(spec)
    singles = {name: execute(RunSpec(controller=name, scenario="paper", duration=0.8)) for name in CONTROLLER_NAMES}
    assert list(result.summaries) == list(CONTROLLER_NAMES)
    for name in CONTROLLER_NAMES:
        compared = {k: v for k, v in result.summaries[name].items() if k not in TIMING}
        single = {k: v for k, v in singles[name].items() if k not in TIMING}
        assert compared == single, name
        assert len(result.traces[name].t) == result.summaries[name]["steps"]
    assert paper_table(result.summaries) == paper_table(singles)
    assert result.summaries["unconstrained"]["diverged"] and not result.summaries["proposed"]["diverged"]


def test_run_compare_prints_the_table_and_writes_all_four(tmp_path: Path) -> None:
    summary, record = tmp_path / "s.json", tmp_path / "c.rrd"
    out = cli("run", "--compare", "--duration", "0.3", "--summary", str(summary), "--record", str(record), "--quiet")
    assert out.returncode == 0, out.stderr
    summaries = json.loads(summary.read_text())
    assert list(summaries) == list(CONTROLLER_NAMES)
    for name in CONTROLLER_NAMES:
        assert summaries[name]["controller"] == name and summaries[name]["steps"] == 300
        assert f"| `{name}` |" in out.stdout
    series = scalar_series(record)
    for name in CONTROLLER_NAMES:
        mu = series[f"compare/{name}/plots/mu"]
        assert mu.shape == (300, 1) and mu.min() == pytest.approx(summaries[name]["min_mu"])
    assert not any(path.startswith("plots/") for path in series)  # nothing under the single-arm paths


@pytest.mark.slow
def test_paper_writes_figures_table_and_recording(tmp_path: Path) -> None:
    out = cli("paper", "--out", str(tmp_path / "fig"), "--duration", "1.0", "--quiet")
    assert out.returncode == 0, out.stderr
    d = tmp_path / "fig"
    table = (d / "table.md").read_text()
    summaries = json.loads((d / "summary.json").read_text())
    assert "diverges at 0.61 s" in table and all(f"`{name}`" in table for name in CONTROLLER_NAMES)
    image = matplotlib.image.imread(d / "paper.png")[..., :3]
    assert image.shape[0] > 500 and image.shape[1] > 500
    for name, rgb in CONTROLLER_COLORS.items():  # every controller's trace is drawn, in its colour
        drawn = np.all(np.abs(image * 255 - np.array(rgb)) < 12, axis=-1).sum()
        assert drawn > 200, (name, drawn)
    svg = ET.parse(d / "paper.svg").getroot()
    assert svg.tag.endswith("svg")
    labels = "".join(svg.itertext())
    assert all(name in labels for name in CONTROLLER_NAMES) and "diverges at 0.61 s" in labels
    series = scalar_series(d / "paper.rrd")
    for name in CONTROLLER_NAMES:
        assert series[f"compare/{name}/plots/V"].shape[0] == summaries[name]["steps"]
    assert summaries["unconstrained"]["steps"] < 1000 == summaries["proposed"]["steps"]


def test_paper_refuses_an_out_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    target = tmp_path / "taken"
    target.write_text("not a directory")
    assert "--out" in usage_error(capsys, "paper", "--out", str(target), "--duration", "0.1", "--quiet")
