"""The manipulability exponential CBF (paper eq. 15) as one linear row in q̈.

h = μ − ε, ḣ = J_μ v, ḧ = J_μ q̈ + J̇_μ v. Requiring ḧ ≥ −α₁ h − α₂ ḣ gives

    J_μ q̈ ≥ −J̇_μ v − α₁ (μ − ε) − α₂ J_μ v.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .params import Params
from .robot import Terms


class BarrierRow(NamedTuple):
    """a · q̈ ≥ b, and the barrier value h = μ − ε."""

    a: np.ndarray  # (nv,) J_μ
    b: float
    h: float


def manipulability_row(terms: Terms, params: Params) -> BarrierRow:
    """The ECBF row at this tick."""
    h = terms.mu - params.epsilon
    b = -terms.Jdot_mu_v - params.alpha1 * h - params.alpha2 * terms.mu_dot
    return BarrierRow(a=terms.J_mu, b=b, h=h)
