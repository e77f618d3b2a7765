"""Compile (or load) every controller kernel before the first tick, with progress.

numba compiles a kernel at its first call; on a fresh install that is ~1.5 min for all of them, which a
user would take for a hang. `scripts/setup.sh` runs this module once (`python -m app.warmup`), and the
CLI calls `ensure_compiled` before it starts, which says what it does when the cache is cold.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

import numpy as np

from controllers import CONTROLLER_NAMES, qp
from controllers.jit import cached
from controllers.observer import DisturbanceFilter, tool_force_distances
from controllers.robot import TermsLayout
from controllers.sampling import min_sampling_margin, sampling_margin

from .world.robots import DEFAULT_ROBOT, get_scenario, load_robot

MESSAGE = "compiling controller kernels (first start only, ~1.5 min)…"


def warm_up(progress: Callable[[int, int, str], None] = lambda i, n, name: None, robot: str = DEFAULT_ROBOT) -> None:
    """Run one discarded step of each controller on `robot`, which compiles every kernel for its joint count (or
    loads it from numba's cache), solve through piqp's path, and compute a run's statistics of one tick (their
    kernels); `progress(i, n, name)` is called before each of the n controllers."""
    from .world.session import Session

    session = None
    for i, name in enumerate(CONTROLLER_NAMES):
        progress(i, len(CONTROLLER_NAMES), name)
        if session is None:  # the model's and the reference's kernels come with the first controller
            session = Session(get_scenario("paper", robot), controller_name=name)
        else:
            session.controller(name)
    qp.warm_up()  # piqp's path, which a step along the scenario does not reach
    # A tick of a controller whose model learns the payload (controllers/payload.py: the estimate's kernels, which a
    # tick of the first controller does not reach); a run's statistics (app/studies/experiment.py) fold chunks of
    # ticks like this one.
    session.request(controller="proposed")
    tick = session.tick()
    packed, layout, one = np.stack([tick.terms.packed]), tick.terms.layout, np.ones(1)
    min_sampling_margin(packed, layout, session.params, session.dt)
    sampling_margin(tick.terms, session.params, session.dt)  # the page reads it (`Tick.sampling_margin`)
    tool_force_distances(packed, layout, np.stack([tick.tau_ext_estimate]), np.stack([tick.tau_applied]))
    session.payload.carried_torque(session.terms(), 0.0)  # the model's payload changing (`Session._learn_payload`)
    DisturbanceFilter(len(tick.v)).steps_unmodelled(packed, layout, np.stack([tick.v]), np.stack([tick.tau_applied]),
                                                     one * session.dt, one)  # fmt: skip


def ensure_compiled(out: TextIO = sys.stderr, quiet: bool = False, robot: str = DEFAULT_ROBOT) -> bool:
    """Compile the kernels for `robot` (a name or folder, `load_robot`'s argument) if numba's cache lacks any or
    holds none for its joint count, printing `MESSAGE` and one line per controller; True if it had to compile."""
    if cached(TermsLayout(len(load_robot(robot).joint_names)).dtype):
        return False
    started = time.perf_counter()

    def progress(i: int, n: int, name: str) -> None:
        if not quiet:
            print(f"  [{i + 1}/{n}] {name} ({time.perf_counter() - started:.0f} s)", file=out, flush=True)

    if not quiet:
        print(MESSAGE, file=out, flush=True)
    warm_up(progress, robot)
    if not quiet:
        print(f"  done in {time.perf_counter() - started:.0f} s", file=out, flush=True)
    return True


if __name__ == "__main__":
    ensure_compiled(sys.stdout)
