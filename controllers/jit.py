"""The one decorator for compiled kernels: numba, cached on disk, numpy's error model.

At 7 joints and 13 QP variables numpy's per-call overhead (~1–5 µs a call) would dominate a controller
step, so each tick's small dense algebra runs in a few compiled kernels. `error_model="numpy"` drops the
ZeroDivisionError checks that keep numba's loops from being tight (a division by zero gives inf/NaN,
which the QP layer's finiteness check catches).
"""

from __future__ import annotations

import numba

kernel = numba.njit(cache=True, error_model="numpy")
