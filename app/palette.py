"""One colour per controller, shared by the page, the Rerun blueprint and the paper's figures (RGB, 0–255)."""

from __future__ import annotations

CONTROLLER_COLORS: dict[str, tuple[int, int, int]] = {
    "unconstrained": (214, 39, 40),  # red: diverges at the singularity
    "damped_ls": (255, 127, 14),  # orange
    "standard_qp": (148, 103, 189),  # purple: μ held, V̇ ≤ 0 lost
    "proposed": (44, 160, 44),  # green: both held
}
EPSILON_COLOR = (90, 90, 90)


def hex_color(rgb: tuple[int, int, int]) -> str:
    """'#rrggbb' for an RGB triple (matplotlib, CSS)."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)
