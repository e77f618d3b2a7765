"""The manipulability exponential CBF (paper eq. 15) as one linear row in q̈.

h = μ − ε, ḣ = J_μ v, ḧ = J_μ q̈ + J̇_μ v. Requiring ḧ ≥ −α₁ h − α₂ ḣ gives

    J_μ q̈ ≥ −J̇_μ v − α₁ (μ − ε) − α₂ J_μ v.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import kernel
from .params import Params
from .robot import Terms


class BarrierRow(NamedTuple):
    """a · q̈ ≥ b, and the barrier value h = μ − ε."""

    a: np.ndarray  # (nv,) J_μ
    b: float
    h: float


def manipulability_row(terms: Terms, params: Params) -> BarrierRow:
    """The ECBF row at this tick."""
    h, b = ecbf_kernel(terms.packed, terms.layout.dtype, params.epsilon, params.alpha1, params.alpha2)
    return BarrierRow(a=terms.J_mu, b=b, h=h)


@kernel
def ecbf_kernel(packed, layout, epsilon, alpha1, alpha2):  # noqa: ANN001, ANN202
    """h and b of the row from the `Terms` buffer; compiled code (the proposed QP) calls it directly."""
    t = packed.view(layout)[0]
    h = t.mu - epsilon
    return h, -t.Jdot_mu_v - alpha1 * h - alpha2 * t.mu_dot
