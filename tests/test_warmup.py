"""First start: the kernels compile before the first tick, and a cold numba cache is detected."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from app.warmup import ensure_compiled, warm_up
from controllers.jit import KERNELS, cached

ROOT = Path(__file__).resolve().parent.parent


def test_warm_up_leaves_every_kernel_cached(capsys) -> None:
    warm_up()
    assert len(KERNELS) > 10 and cached()  # a kernel the warm-up missed would make every start look cold
    assert ensure_compiled() is False and capsys.readouterr().err == ""  # warm: silent


def test_an_empty_cache_is_detected_as_cold(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    result = subprocess.run([sys.executable, "-c", "from controllers.jit import cached; print(cached())"],
                            capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)  # fmt: skip
    assert result.stdout.strip() == "False", result.stderr


LOADS_NOTHING_LATE = """
from controllers.jit import KERNELS, load_cached
from tests.test_robustness import BEYOND_THE_WRIST
from app.studies.runspec import execute
loaded = load_cached()
before = sum(len(d.overloads) for d in KERNELS)
summary = execute(BEYOND_THE_WRIST)
print(loaded, before, sum(len(d.overloads) for d in KERNELS), summary["relaxed_steps"])
"""


def test_loading_the_cache_up_front_leaves_nothing_for_a_rare_path_to_load() -> None:
    """The served loop calls `load_cached` before its first tick: in a fresh process, a run that reaches the soft
    fallback (a push beyond the motors) afterwards loads no kernel (each late load stalled the tick ~15 ms)."""
    warm_up()  # the cache holds every kernel's overloads, the fallback's included (the run below, once)
    subprocess.run([sys.executable, "-c", LOADS_NOTHING_LATE], capture_output=True, cwd=ROOT, timeout=300, check=True)
    result = subprocess.run([sys.executable, "-c", LOADS_NOTHING_LATE], capture_output=True, text=True, cwd=ROOT,
                            timeout=300)  # fmt: skip
    loaded, before, after, relaxed = map(int, result.stdout.split())
    assert loaded >= len(KERNELS) and after == before and relaxed > 0, result.stderr
