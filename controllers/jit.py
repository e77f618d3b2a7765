"""The one decorator for compiled kernels: numba, cached on disk, numpy's error model.

At 7 joints and 13 QP variables numpy's per-call overhead (~1–5 µs a call) would dominate a controller
step, so each tick's small dense algebra runs in a few compiled kernels. `error_model="numpy"` drops the
ZeroDivisionError checks that keep numba's loops from being tight (a division by zero gives inf/NaN,
which the QP layer's finiteness check catches).

Compiling them all takes ~30 s the first time; later processes load them from numba's on-disk cache in
well under a second. `cached()` tells the two cases apart, so the app can say what it is doing.
"""

from __future__ import annotations

from typing import Callable

import numba
import numpy as np

_njit = numba.njit(cache=True, error_model="numpy")
KERNELS: list[numba.core.registry.CPUDispatcher] = []  # every kernel, in import order


def kernel(func: Callable) -> numba.core.registry.CPUDispatcher:
    """Compile `func` lazily (at its first call) with the project's options, and register it."""
    dispatcher = _njit(func)
    KERNELS.append(dispatcher)
    return dispatcher


def load_cached() -> int:
    """Load every overload numba's disk cache holds for the current code into this process; returns how many.

    A kernel is loaded at its first call (~15 ms each): in a real-time loop a path first reached late (the soft
    fallback where the rows conflict, the recovery law) then stalls the control thread, ~0.1 s for the fallback's
    ten. Entries of other code versions or machines are skipped, so this never compiles. Private API of numba's
    cache (as `cached`): if that changes, it loads nothing and the first calls load lazily as before.
    """
    loaded = 0
    for d in KERNELS:
        try:
            index = d._cache._cache_file._load_index()
            current = [key[0] for key in index if key == d._cache._index_key(key[0], d.targetctx.codegen())]
            for sig in current:
                d.compile(sig)  # found in the cache: a load
                loaded += 1
        except Exception:  # noqa: BLE001, S112 — numba's internals moved: leave the loads to the first calls
            continue
    return loaded


def cached(record: np.dtype | None = None) -> bool:
    """Whether every kernel has a fresh entry in numba's on-disk cache (so no call will compile); with `record`
    (an arm's `TermsLayout.dtype`), also whether every kernel that takes a record was compiled for this one: an arm
    of another joint count passes another record type, which its first tick would compile (~50 s for a 6-joint
    arm, the page frozen).

    Reads numba's cache index (private API, numba 0.60–0.69): if that changes, this answers False, which
    only costs an unneeded "compiling" message.
    """
    try:
        indexes = [d._cache._cache_file._load_index() for d in KERNELS]
    except Exception:  # noqa: BLE001 — numba's internals moved: assume cold
        return False
    if not all(indexes) or record is None:
        return all(indexes)
    wanted = numba.typeof(record)
    signatures = [[key[0] for key in index] for index in indexes]
    takes_records = [s for s in signatures if any(isinstance(t, numba.types.DType) for sig in s for t in sig)]
    return all(any(wanted in sig for sig in s) for s in takes_records)
