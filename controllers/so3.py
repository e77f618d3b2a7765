"""SO(3) exponential and logarithm as compiled kernels, for the reference system's per-tick step.

pinocchio has both (`pin.exp3`, `pin.log3`, the tests' oracle); called from Python, each costs ~1.5 µs
plus the numpy glue around it, about 8 µs a tick for the reference's integration and its PD input.
Compiled, they run inside one kernel each with the rest of that arithmetic.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel

SMALL_ANGLE = 1e-4  # rad: below it the series forms are exact to round-off
SYMMETRIC_ABOVE = 2.5  # rad: above it log3 reads the axis off the symmetric part (1/sin θ would amplify round-off)


@kernel
def exp3(w: np.ndarray) -> np.ndarray:
    """R = Exp(w) by Rodrigues' formula, R = I + a [w]× + b [w]×², a = sin θ/θ, b = (1 − cos θ)/θ²."""
    theta2 = w @ w
    theta = np.sqrt(theta2)
    if theta < SMALL_ANGLE:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2
    x, y, z = w[0], w[1], w[2]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1], R[1, 0] = b * x * y - a * z, b * x * y + a * z
    R[0, 2], R[2, 0] = b * x * z + a * y, b * x * z - a * y
    R[1, 2], R[2, 1] = b * y * z - a * x, b * y * z + a * x
    return R


@kernel
def log3(R: np.ndarray) -> np.ndarray:
    """w = Log(R), |w| ≤ π: the axis-angle vector of a rotation matrix.

    vee(R − Rᵀ)/2 = sin θ · axis and tr R = 1 + 2 cos θ give θ and, for small and middle angles,
    w = θ/sin θ · vee(...); toward π, where sin θ → 0, the axis comes from the symmetric part,
    (R + Rᵀ)/2 − cos θ I = (1 − cos θ) axis axisᵀ, with the sign of vee."""
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    s = np.empty(3)
    s[0] = 0.5 * (R[2, 1] - R[1, 2])
    s[1] = 0.5 * (R[0, 2] - R[2, 0])
    s[2] = 0.5 * (R[1, 0] - R[0, 1])
    theta = np.arctan2(np.sqrt(s @ s), c)  # not arccos(c), which loses digits near 0 and π
    if theta < SMALL_ANGLE:
        return s * (1.0 + theta * theta / 6.0)  # θ / sin θ
    if theta < SYMMETRIC_ABOVE:
        return s * (theta / np.sin(theta))
    B = 0.5 * (R + R.T)
    for i in range(3):
        B[i, i] -= c
    j = np.argmax(np.array([B[0, 0], B[1, 1], B[2, 2]]))
    axis = B[:, j] / np.sqrt(B[j, j] * (1.0 - c))
    if axis @ s < 0.0:
        axis = -axis
    return theta * axis
