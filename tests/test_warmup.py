"""First start: the kernels compile before the first tick, a cold numba cache is detected, and nothing a user does
afterwards compiles again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from app.warmup import ensure_compiled, warm_up
from controllers.jit import KERNELS, cached
from controllers.robot import TermsLayout

ROOT = Path(__file__).resolve().parent.parent


def test_warm_up_leaves_every_kernel_cached(capsys) -> None:
    warm_up()
    assert len(KERNELS) > 10 and cached()  # a kernel the warm-up missed would make every start look cold
    assert ensure_compiled() is False and capsys.readouterr().err == ""  # warm: silent


def test_an_arm_of_another_joint_count_is_cold_until_compiled_for() -> None:
    """`cached` given an arm's record type: the 7-joint arms' after the warm-up, not one that no arm has (three
    joints), nor one that only some kernels were compiled for (two: test_telemetry.py's buffer of a two-joint arm), so
    `ensure_compiled` compiles for a user's 6-joint arm, saying so, before its first tick rather than in it (~50 s
    with the page frozen)."""
    warm_up()
    assert cached(TermsLayout(7).dtype)
    assert not cached(TermsLayout(3).dtype) and not cached(TermsLayout(2).dtype)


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


EVERY_PATH_AFTER_WARM_UP = """
import json
from app.studies.experiment import Drag, Push
from app.studies.runspec import RunSpec, execute
from app.warmup import warm_up
from app.world.robots import SCENARIO_NAMES, robot_names
from controllers import CONTROLLER_NAMES
from controllers.jit import KERNELS
warm_up()
before = [len(d.overloads) for d in KERNELS]
for robot in robot_names():
    for scenario in SCENARIO_NAMES:
        for controller in CONTROLLER_NAMES:
            for limits in (None, "motors"):
                execute(RunSpec(controller=controller, scenario=scenario, robot=robot, duration=0.04, payload_kg=1.0,
                                pushes=(Push(0.005, (30.0, -20.0, 10.0), 0.01),),
                                drags=(Drag(0.02, (0.0, 0.0, 0.1), ramp=0.01, hold=0.01),), torque_limits=limits,
                                qp_torque_limits=limits is not None))
print(json.dumps({d.__name__: len(d.overloads) - n for d, n in zip(KERNELS, before) if len(d.overloads) > n}))
"""


def test_nothing_a_run_or_the_page_does_after_the_warm_up_compiles_again() -> None:
    """Every robot, scenario and controller, pushed, dragged, loaded and within the motors or not, calls the kernels
    with the argument types the warm-up compiled: any other (a column-major R from pinocchio's poses made the
    `reachable` and `overhead` scenarios' first tick compile `_tick` again, 40 s on a fresh install) is a compile
    at a user's first click. Counted in a fresh process, which holds only what it used."""
    result = subprocess.run([sys.executable, "-c", EVERY_PATH_AFTER_WARM_UP], capture_output=True, text=True, cwd=ROOT,
                            timeout=600, check=False)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[-1]) == {}
