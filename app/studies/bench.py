"""`passivity-cbf bench`: per-step time of each controller, split into phases, against the floor.

States are taken along the `paper` scenario's trajectory under the proposed controller, so the ECBF and
the V̇ row are active on part of them. Each controller is timed on every state (`repeat` passes after one
warm-up pass; in alternating blocks of consecutive states, so that the machine's speed drifting during
the run affects all of them alike): model terms, QP build (task error, barrier row, QP data), QP solve
(input check, piqp setup and solve) and the rest (torque, fallback check, diagnostics). The floor, in the
same run: the pinocchio calls a step needs alone (`RobotModel.pinocchio_pass`), and one bare piqp setup +
solve of the proposed QP at the same state. Closed-loop throughput: simulated seconds per wall second of a
headless `run` of the proposed controller at 1 kHz, with and without a Rerun recording, after one discarded
second. Sweep throughput: runs per second of one short local sweep on 1 worker and on every core, and the
parallel efficiency.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers import CONTROLLER_NAMES, Goal, Params, ReferenceState, reference_input

from .. import telemetry
from ..usage import check_positive, check_writable, fail
from ..warmup import ensure_compiled
from ..world.robots import DEFAULT_ROBOT, RobotError, get_scenario, load_robot
from ..world.session import Session
from . import experiment


@dataclass(frozen=True)
class BenchState:
    q: np.ndarray
    v: np.ndarray
    reference: ReferenceState
    goal: Goal
    cbf_active: bool
    passivity_active: bool
    tau_applied: np.ndarray  # the torque applied over the tick before (the observer's input)


def percentiles(samples_s: list[float] | np.ndarray) -> dict[str, float]:
    """median, p90, p99, max of a list of durations, in µs."""
    us = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(us)), "p90": float(np.percentile(us, 90)),
            "p99": float(np.percentile(us, 99)), "max": float(us.max())}  # fmt: skip


def collect_states(n_states: int, duration_s: float = 10.0, robot: str = DEFAULT_ROBOT) -> list[BenchState]:
    """n_states states evenly spaced in time along the paper scenario under the proposed controller."""
    session = Session(get_scenario("paper", robot), controller_name="proposed")
    n_steps = round(duration_s * session.control_rate)
    applied = np.zeros(session.robot.nv)
    keep = set(np.linspace(0, n_steps - 1, n_states).round().astype(int).tolist())
    states = []
    for k in range(n_steps):
        tick = session.tick()
        if k in keep:
            c = tick.command
            states.append(BenchState(tick.q, tick.v, tick.reference, tick.goal, c.cbf_active, c.passivity_active,
                                     applied))  # fmt: skip
        applied = tick.command.tau
        if tick.diverged:
            raise RuntimeError("the proposed controller diverged on the paper scenario")
    return states


def _floor_problems(session: Session, states: list[BenchState], params: Params) -> list[tuple]:
    """The proposed QP at each state as piqp receives it (whitened), in piqp's own argument form (P, c, G, h_l,
    h_u). Solved at every state, also where the controller needs no solve (every row slack)."""
    robot, proposed = session.robot, session.controller("proposed")
    problems = []
    for s in states:
        terms = robot.terms(s.q, s.v)
        u_nom = reference_input(s.reference, s.goal, params)
        qp = proposed.problem(terms, s.reference, u_nom, params, np.zeros(terms.v.shape[0]))[0]  # whitened: identity Hessian
        problems.append((np.eye(qp.c.shape[0]), qp.c, np.asfortranarray(qp.G), np.full(qp.h.shape[0], -np.inf), qp.h))
    return problems


BLOCK = 50  # states per timed block


def time_steps(session: Session, states: list[BenchState], params: Params, repeat: int) -> dict[str, dict]:
    """Per-step times (s) of the floor and of every controller. One warm-up pass first.

    Each is timed the way it runs in a loop, over blocks of `BLOCK` consecutive states; the blocks of the
    floor's two parts and of the four controllers alternate, in an order rotated from block to block, so
    that a change in the machine's speed during the run affects all of them alike. (Alternating state by
    state instead would make each one run with the others' code and data in the caches: ~10 µs slower a
    step, a cost no real loop pays.)

    Returns {"floor": {"pinocchio": [...], "piqp": [...]}, NAME: {"total", "terms", "qp_build", "qp_solve",
    "observer", "rest": [...]}}. A controller's step is what a tick runs for it: the model terms, the external-torque
    observer's update (with the payload estimate's, for the QP controllers: "observer") and the controller's step."""
    robot, observer, payload, dt = session.robot, session.observer, session.payload, session.dt
    rated = session.description.max_payload_kg
    controllers = {name: session.controller(name) for name in CONTROLLER_NAMES}
    piqp_solvers = {}
    problems = _floor_problems(session, states, params)
    u_noms = [reference_input(s.reference, s.goal, params) for s in states]
    out: dict[str, dict] = {"floor": {"pinocchio": [], "piqp": []}}
    for name in controllers:
        out[name] = {"total": [], "terms": [], "observer": [], "qp_build": [], "qp_solve": [], "rest": []}

    def floor_pinocchio(block: range, keep: bool) -> None:
        for i in block:
            start = time.perf_counter()
            robot.pinocchio_pass(states[i].q, states[i].v)
            done = time.perf_counter()
            if keep:
                out["floor"]["pinocchio"].append(done - start)

    def floor_piqp(block: range, keep: bool) -> None:
        for i in block:
            P, c, G, h_l, h_u = problems[i]
            solver = piqp_solvers.get(h_u.shape[0])
            if solver is None:
                solver = piqp_solvers[h_u.shape[0]] = controllers["proposed"].solver.configured_piqp()
            start = time.perf_counter()
            solver.setup(P, c, None, None, G, h_l, h_u)  # positional, as the controllers call it
            solver.solve()
            done = time.perf_counter()
            if keep:
                out["floor"]["piqp"].append(done - start)

    def controller(name: str) -> Callable[[range, bool], None]:
        ctrl, phases = controllers[name], out[name]
        learns = ctrl.learns_payload

        def run(block: range, keep: bool) -> None:
            for i in block:
                state = states[i]
                start = time.perf_counter()
                terms = robot.terms(state.q, state.v)
                terms_done = time.perf_counter()
                tau_ext = observer.update(terms, state.tau_applied, dt, params.observer_gain)
                if learns:
                    payload.update(terms, observer.residual, robot.payload, dt, params.payload_window, rated)
                observed = time.perf_counter()
                command = ctrl.step(terms, state.reference, u_noms[i], params, tau_ext)
                done = time.perf_counter()
                if keep:
                    total, t_terms, t_obs = done - start, terms_done - start, observed - terms_done
                    phases["total"].append(total)
                    phases["terms"].append(t_terms)
                    phases["observer"].append(t_obs)
                    phases["qp_build"].append(command.build_time_s)
                    phases["qp_solve"].append(command.solve_time_s)
                    phases["rest"].append(total - t_terms - t_obs - command.build_time_s - command.solve_time_s)

        return run

    runners = [floor_pinocchio, floor_piqp] + [controller(name) for name in controllers]
    blocks = [range(k, min(k + BLOCK, len(states))) for k in range(0, len(states), BLOCK)]
    for rep in range(repeat + 1):
        for b, block in enumerate(blocks):
            turn = rep * len(blocks) + b
            for r in range(len(runners)):
                runners[(r + turn) % len(runners)](block, rep > 0)
    return out


def closed_loop(duration_s: float, record: bool, robot: str = DEFAULT_ROBOT) -> float:
    """Simulated seconds per wall second of a headless proposed run on the paper scenario at 1 kHz."""
    session = Session(get_scenario("paper", robot), controller_name="proposed")
    recs, buffer = [], telemetry.TickBuffer(block=500)
    with tempfile.TemporaryDirectory() as tmp:
        if record:
            recs.append(telemetry.file_recording(Path(tmp) / "bench.rrd"))

        def on_tick(tick) -> None:
            if recs and buffer.add(tick, session.params.epsilon):
                buffer.flush(recs)

        start = time.perf_counter()
        summary = experiment.run(session, duration_s, on_tick=on_tick if record else None)
        if recs:
            buffer.flush(recs)
            recs[0].flush()
            recs[0].disconnect()
        wall = time.perf_counter() - start
    return summary["duration_s"] / wall


CLOSED_LOOP_RUNS = 3  # closed loops of each kind a bench times; it reports their median


def closed_loops(duration_s: float, robot: str = DEFAULT_ROBOT, runs: int = CLOSED_LOOP_RUNS) -> dict:
    """`closed_loop` without and with a recording, `runs` of each in turn after one discarded second (as the step
    blocks discard a pass: a process's first closed loop ran 5–10 % slower than its second, 8.6–9.1 against 9.6–9.8
    simulated s per wall s in three processes each, December 18). The figures are the medians, the runs are listed:
    on this host class one loop read anywhere in 9.1–10.5 within minutes (December 19)."""
    closed_loop(min(1.0, duration_s), record=False, robot=robot)
    plain, recording = [], []
    for _ in range(runs):
        plain.append(closed_loop(duration_s, record=False, robot=robot))
        recording.append(closed_loop(duration_s, record=True, robot=robot))
    return {"sim_s_per_wall_s": float(np.median(plain)), "sim_s_per_wall_s_recording": float(np.median(recording)),
            "sim_s_per_wall_s_runs": plain, "sim_s_per_wall_s_recording_runs": recording}  # fmt: skip


def closed_loops_in_a_fresh_process(duration_s: float, robot: str = DEFAULT_ROBOT) -> dict:
    """`closed_loops` in a process of its own, as `passivity-cbf run` runs, apart from the states and sessions the
    step blocks leave behind in this one."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(closed_loops, duration_s, robot).result()


def _spin(iterations: int) -> float:
    """A pure-Python loop (no memory traffic, no locks); returns nothing useful but its own duration."""
    start = time.perf_counter()
    x = 0
    for i in range(iterations):
        x += i
    return time.perf_counter() - start


def machine_parallel_efficiency(workers: int, iterations: int = 2_500_000) -> float:
    """What the machine gives `workers` processes at once: the wall time of one loop in one process over
    that of `workers` such loops in `workers` processes (1.0 = every core free; a host whose cores other
    jobs hold gives less). The ceiling for the sweep's parallel efficiency, measured in the same call."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_spin, [iterations // 10] * workers))  # start every process before timing
        walls = {}
        for n in (1, workers, 1, workers):
            start = time.perf_counter()
            list(pool.map(_spin, [iterations] * n))
            walls[n] = walls.get(n, 0.0) + time.perf_counter() - start
    return walls[1] / walls[workers]


def sweep_throughput(runs: int, run_s: float, workers: int | None = None, rounds: int = 2,
                     robot: str = DEFAULT_ROBOT) -> dict:  # fmt: skip
    """Runs per wall second of the same short local sweep on 1 worker and on `workers` (default: every core):
    `runs` proposed-controller runs of `run_s` simulated s toward random goals 0.3–0.7 m from the shoulder
    (all reachable, so the runs cost about the same). Both pools are started and warmed up first; then the
    sweep runs `rounds` times on each, alternating (1, n, n, 1, ...), so that a change in the machine's load
    during the measurement weighs on both alike. parallel_efficiency = runs_per_s_n / (workers · runs_per_s_1);
    machine_parallel_efficiency is the mean of that measure before and after."""
    from .runspec import RunSpec
    from .sweep.axes import build_tasks, random_goals
    from .sweep.pool import LocalPool

    workers = workers or os.cpu_count() or 1
    axes = {"controller": ["proposed"], "epsilon": [Params().epsilon], "control_rate": [1000.0], "push": [0.0]}
    tasks = build_tasks(RunSpec(scenario="reachable", robot=robot, duration=run_s), random_goals(runs, 0.3, 0.7, seed=0), axes, 0)
    pools = {1: LocalPool(1, ["proposed"]), workers: LocalPool(workers, ["proposed"])}
    wall = dict.fromkeys(pools, 0.0)
    try:
        for pool in pools.values():
            pool.start()
        machine_before = machine_parallel_efficiency(workers)
        for r in range(rounds):
            for n in (1, workers) if r % 2 == 0 else (workers, 1):
                start = time.perf_counter()
                pools[n].run(tasks, lambda row: None)
                wall[n] += time.perf_counter() - start
    finally:
        for pool in pools.values():
            pool.close()
    one, many = rounds * len(tasks) / wall[1], rounds * len(tasks) / wall[workers]
    return {"workers": workers, "runs": len(tasks), "run_s": run_s, "rounds": rounds, "runs_per_s_1": one,
            "runs_per_s_n": many, "parallel_efficiency": many / (workers * one),
            "machine_parallel_efficiency": (machine_before + machine_parallel_efficiency(workers)) / 2}  # fmt: skip


def run_bench(n_states: int, repeat: int, closed_loop_s: float, progress=print, sweep_runs: int = 16,
              sweep_run_s: float = 2.0, robot: str = DEFAULT_ROBOT) -> dict:  # fmt: skip
    """All measurements of `passivity-cbf bench` as one JSON-ready dict."""
    progress(f"bench: collecting {n_states} states along the paper trajectory ...")
    states = collect_states(n_states, robot=robot)
    params = Params()
    session = Session(get_scenario("paper", robot))
    result: dict = {
        "machine": {"cpus": os.cpu_count(), "cpu_model": cpu_model(), "load_average_1m": os.getloadavg()[0],
                    "python": platform.python_version(), "platform": platform.platform()},
        "config": {"robot": robot, "states": n_states, "repeat": repeat, "closed_loop_s": closed_loop_s},
        "states": {"count": len(states), "cbf_active": sum(s.cbf_active for s in states),
                   "passivity_active": sum(s.passivity_active for s in states)},
    }
    progress(f"bench: {len(states)} states × {repeat} passes, floor and the four controllers in alternating blocks ...")
    times = time_steps(session, states, params, repeat)
    floor_us = {k: percentiles(v) for k, v in times["floor"].items()}
    floor_median = floor_us["pinocchio"]["median"] + floor_us["piqp"]["median"]
    result["floor"] = {"pinocchio_us": floor_us["pinocchio"], "piqp_us": floor_us["piqp"],
                       "median_sum_us": floor_median}  # fmt: skip
    result["controllers"] = {}
    for name in CONTROLLER_NAMES:
        phases = times[name]
        total = percentiles(phases["total"])
        result["controllers"][name] = {
            "step_us": total,
            "phases_us": {k: percentiles(v) for k, v in phases.items() if k != "total"},
            "ratio_to_floor": total["median"] / floor_median,
        }
    progress(f"bench: closed loop, {closed_loop_s:g} s simulated, without and with recording ...")
    result["closed_loop"] = closed_loops_in_a_fresh_process(closed_loop_s, robot)
    progress(f"bench: sweep throughput, {sweep_runs} runs of {sweep_run_s:g} s on 1 worker and on every core ...")
    result["sweep"] = sweep_throughput(sweep_runs, sweep_run_s, robot=robot)
    result["machine"]["load_average_1m_end"] = os.getloadavg()[0]
    return result


def cpu_model() -> str:
    """The host's CPU model as the OS names it (speed figures are only comparable on the same one)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def format_table(r: dict) -> str:
    """The human-readable table of a bench result."""
    lines = [
        f"passivity-cbf bench ({r['config'].get('robot', DEFAULT_ROBOT)}): {r['states']['count']} states along the "
        f"paper trajectory (ECBF active on "
        f"{r['states']['cbf_active']}, V̇ row active on {r['states']['passivity_active']}), {r['config']['repeat']} "
        f"passes; load average {r['machine']['load_average_1m']:.2f} → {r['machine']['load_average_1m_end']:.2f} "
        f"on {r['machine']['cpus']} CPUs ({r['machine'].get('cpu_model', 'unknown CPU')})",
        "",
        f"{'per step, µs':<22}{'median':>8}{'p90':>8}{'p99':>8}{'max':>8}   {'terms':>6}{'build':>7}{'solve':>7}"
        f"{'rest':>6}   {'× floor':>7}",
    ]  # fmt: skip
    for name, c in r["controllers"].items():
        s, ph = c["step_us"], c["phases_us"]
        lines.append(f"{name:<22}{s['median']:8.1f}{s['p90']:8.1f}{s['p99']:8.1f}{s['max']:8.0f}   "
                     f"{ph['terms']['median']:6.1f}{ph['qp_build']['median']:7.1f}{ph['qp_solve']['median']:7.1f}"
                     f"{ph['rest']['median']:6.1f}   {c['ratio_to_floor']:7.2f}")  # fmt: skip
    f = r["floor"]
    for label, key in (("floor: pinocchio", "pinocchio_us"), ("floor: one piqp solve", "piqp_us")):
        s = f[key]
        lines.append(f"{label:<22}{s['median']:8.1f}{s['p90']:8.1f}{s['p99']:8.1f}{s['max']:8.0f}")
    lines.append(f"{'floor: sum of medians':<22}{f['median_sum_us']:8.1f}")
    cl = r["closed_loop"]
    spread = {key: f"{min(cl[key + '_runs']):.1f}–{max(cl[key + '_runs']):.1f}"
              for key in ("sim_s_per_wall_s", "sim_s_per_wall_s_recording")}  # fmt: skip
    lines += ["", f"closed loop (proposed, 1 kHz): {cl['sim_s_per_wall_s']:.1f} simulated s per wall s "
              f"({spread['sim_s_per_wall_s']}), {cl['sim_s_per_wall_s_recording']:.1f} with --record "
              f"({spread['sim_s_per_wall_s_recording']}); medians of {len(cl['sim_s_per_wall_s_runs'])} runs each"]
    sw = r.get("sweep")
    if sw:
        lines.append(f"sweep ({sw['runs']} runs of {sw['run_s']:g} s): {sw['runs_per_s_1']:.2f} runs/s on 1 worker, "
                     f"{sw['runs_per_s_n']:.2f} on {sw['workers']}; parallel efficiency {sw['parallel_efficiency']:.2f} "
                     f"(the machine's, for a bare loop in {sw['workers']} processes: "
                     f"{sw['machine_parallel_efficiency']:.2f})")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    check_positive(("--states", args.states), ("--repeat", args.repeat), ("--closed-loop-s", args.closed_loop_s),
                   ("--sweep-runs", args.sweep_runs), ("--sweep-run-s", args.sweep_run_s))  # fmt: skip
    if args.json is not None:
        check_writable(args.json, "--json")
    try:
        load_robot(args.robot)
    except RobotError as err:
        raise fail("--robot", str(err)) from None
    ensure_compiled(robot=args.robot)  # after the checks: bad input gets its one line, not the compile progress first
    result = run_bench(args.states, args.repeat, args.closed_loop_s, progress=lambda m: print(m, file=sys.stderr),
                       sweep_runs=args.sweep_runs, sweep_run_s=args.sweep_run_s, robot=args.robot)  # fmt: skip
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(format_table(result))
    return 0
