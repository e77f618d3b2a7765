"""The paper's figures from a compare run (matplotlib, no display): μ with ε, V, V̇ and ‖τ‖ over time, one panel
each, the controllers overlaid in their colours (`palette.py`), each divergence marked where its trace ends."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on a server or in CI
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import NullLocator, SymmetricalLogLocator  # noqa: E402
import numpy as np  # noqa: E402

from ..palette import CONTROLLER_COLORS, EPSILON_COLOR, hex_color  # noqa: E402
from .compare import CompareResult  # noqa: E402

PANELS = (("mu", "manipulability μ", "linear"), ("V", "storage V (J)", "log"), ("Vdot", "V̇ (W)", "symlog"),
          ("tau_norm", "‖τ‖ (N·m)", "log"))  # fmt: skip


def paper_figure(result: CompareResult, title: str) -> plt.Figure:
    """Four panels sharing the time axis; a dotted line and a cross where a controller diverged."""
    fig, axes = plt.subplots(len(PANELS), 1, sharex=True, figsize=(8.0, 9.0), constrained_layout=True)
    for name, trace in result.traces.items():
        data, summary = trace.arrays(), result.summaries[name]
        color = hex_color(CONTROLLER_COLORS[name])
        label = name + (f" (diverges at {summary['diverged_at_s']:.2f} s)" if summary["diverged"] else "")
        for ax, (key, _, _) in zip(axes, PANELS):
            values = data[key]
            if key == "V":  # V ≥ 0; a log axis cannot show exact zeros
                values = np.maximum(values, 1e-12)
            ax.plot(data["t"], values, color=color, linewidth=1.2, label=label)
            if summary["diverged"] and data["t"].size:
                ax.axvline(data["t"][-1], color=color, linestyle=":", linewidth=1.0)
                ax.plot(data["t"][-1], values[-1], marker="x", color=color, markersize=8)
    axes[0].axhline(result.epsilon, color=hex_color(EPSILON_COLOR), linestyle="--", linewidth=1.0,
                    label=f"ε = {result.epsilon:g}")  # fmt: skip
    for ax, (key, ylabel, scale) in zip(axes, PANELS):
        ax.set_ylabel(ylabel)
        if scale == "symlog":  # V̇ spans zero (held) to ±10⁶ W (diverging): a tick every other decade
            ax.set_yscale("symlog", linthresh=1e-6)
            ax.yaxis.set_major_locator(SymmetricalLogLocator(base=100.0, linthresh=1e-6))
            ax.yaxis.set_minor_locator(NullLocator())
        else:
            ax.set_yscale(scale)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    return fig


def write_paper_figures(result: CompareResult, out: Path, title: str, stem: str = "paper") -> list[Path]:
    """`out/<stem>.png` and `out/<stem>.svg`; returns their paths."""
    fig = paper_figure(result, title)
    paths = [out / f"{stem}.png", out / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=120)
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text stays text: searchable, and a smaller file
        fig.savefig(paths[1])
    plt.close(fig)
    return paths
