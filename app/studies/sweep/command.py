"""`passivity-cbf sweep --out DIR ...`: build the tasks, skip the keys DIR already has, run the rest on the
local pool or on Ray with a progress bar on stderr, then write DIR/runs.parquet, DIR/report.md (also on
stdout) and DIR/sweep.rrd. Ctrl-C (SIGINT) stops at once, keeps every finished row and still writes the
outputs; the same command resumes. Exit 0 when every task has a row (error rows included), 130 if stopped.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from controllers import CONTROLLER_NAMES, Params

from ...usage import fail
from ...warmup import ensure_compiled
from ...world.plant import TORQUE_LIMIT_SETS
from ...world.robots import DEFAULT_ROBOT, SCENARIO_NAMES, RobotError, load_robot
from ...world.sim import INTEGRATORS
from ..runspec import RunSpec, SpecError
from . import report
from .axes import GoalsError, Task, build_tasks, parse_goals
from .store import RunStore

AXES = ("robot", "controller", "epsilon", "control_rate", "push", "drag", "payload", "joint_damping", "joint_friction",
        "w1", "w2", "kp_ref", "kd_ref")
REPORT = "report.md"
RRD = "sweep.rrd"
INVOCATIONS = "invocations.jsonl"


def add_parser(sub: argparse._SubParsersAction, finite) -> None:
    """The `sweep` subcommand's options (`finite`: the CLI's finite-float type)."""
    p = sub.add_parser("sweep", help="many runs over goals, controllers, ε, rates, weights, pushes, drags, "
                                     "payloads and joint damping and friction; resumable")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="results directory (resumed if it exists)")
    p.add_argument("--goals", default="random:200", metavar="random:N|grid:N|FILE.csv",
                   help="goal set: N random in the shell, an N×N×N lattice in it, or x y z r p y rows (default random:200)")
    p.add_argument("--shell", nargs=2, type=finite, default=(0.3, 1.6), metavar=("R_MIN", "R_MAX"),
                   help="goal shell radii around (0, 0, 0.3), m (default 0.3 1.6)")
    p.add_argument("--controllers", nargs="+", choices=CONTROLLER_NAMES, default=list(CONTROLLER_NAMES))
    p.add_argument("--epsilon", nargs="+", type=finite, default=[0.03], help="manipulability bounds ε")
    p.add_argument("--control-rate", nargs="+", type=finite, default=[1000.0], help="control rates, Hz")
    p.add_argument("--push", nargs="+", type=finite, default=[0.0], metavar="MAG",
                   help="push magnitudes, N (0: none): one push per run at a quarter of the duration, for 0.2 s, "
                        "in a random direction drawn per run (the same for every controller)")  # fmt: skip
    p.add_argument("--drag", nargs="+", type=finite, default=[0.0], metavar="N",
                   help="mouse-spring force caps, N (0: none): the spring on the last link, its target moved 0.3 m in "
                        "a random direction over 0.3 s from a quarter of the duration and held 1 s")  # fmt: skip
    p.add_argument("--payload", nargs="+", type=finite, default=[0.0], metavar="KG",
                   help="point masses at the tool, plant only, kg")
    p.add_argument("--joint-damping", nargs="+", type=finite, default=[0.0], metavar="D",
                   help="viscous damping on every joint, plant only, N·m·s/rad (the page's slider: 0–2)")
    p.add_argument("--joint-friction", nargs="+", type=finite, default=[0.0], metavar="F",
                   help="dry friction on every joint, plant only, N·m (the page's slider: 0–2)")
    defaults = Params()
    for name, help_ in (("w1", "weights of ‖u_r − u_nom‖²"), ("w2", "weights of the task residual"),
                        ("kp_ref", "reference PD stiffnesses, 1/s²"), ("kd_ref", "reference PD dampings, 1/s")):
        p.add_argument("--" + name.replace("_", "-"), nargs="+", type=finite, default=[getattr(defaults, name)],
                       help=help_)  # fmt: skip
    p.add_argument("--torque-limits", choices=TORQUE_LIMIT_SETS, default=None,
                   help="clamp the plant's motors at these actuators' torque limits")
    p.add_argument("--qp-torque-limits", action="store_true", help="the QP controllers keep |τ| within the motor limits")
    p.add_argument("--duration", type=finite, default=10.0, help="simulated time per run, s (default 10)")
    p.add_argument("--sim-dt", type=finite, default=RunSpec.sim_dt,
                   help=f"largest plant step, s (default {RunSpec.sim_dt:g}): the plant takes a whole number a tick")
    p.add_argument("--integrator", choices=INTEGRATORS, default=RunSpec.integrator,
                   help=f"how MuJoCo steps the plant in every run (default {RunSpec.integrator})")
    p.add_argument("--seed", type=int, default=0, help="seed of the random goals and push directions")
    p.add_argument("--robot", nargs="+", default=[DEFAULT_ROBOT], metavar="NAME|PATH",
                   help=f"arms, each a name under assets/ or a robot folder (default {DEFAULT_ROBOT})")
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default="reachable",
                   help="supplies q₀ and the reference's start (default reachable: at the tool, at rest)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local worker processes (default: cores)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run on Ray: alone starts a local instance (or joins $RAY_ADDRESS); "
                        "ADDRESS joins a cluster (auto, ray://head:10001)")  # fmt: skip
    p.add_argument("--retry-errors", action="store_true",
                   help="run again this sweep's runs that DIR holds as errors (their rows are replaced)")
    p.add_argument("--worst", type=int, default=10, help="worst runs listed in the report (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def tasks_from_args(args: argparse.Namespace) -> list[Task]:
    """The sweep's tasks; UsageError naming the option for bad values."""
    r_min, r_max = args.shell
    if not 0 <= r_min < r_max:
        raise fail("--shell", f"needs 0 ≤ R_MIN < R_MAX, got {r_min} {r_max}")
    if args.workers < 1:
        raise fail("--workers", f"must be at least 1, got {args.workers}")
    if args.worst < 0:
        raise fail("--worst", f"must be non-negative, got {args.worst}")
    for option, values in (("--push", args.push), ("--drag", args.drag), ("--payload", args.payload),
                           ("--joint-damping", args.joint_damping), ("--joint-friction", args.joint_friction)):
        if any(not m >= 0 for m in values):
            raise fail(option, f"values must be non-negative, got {values}")
    for robot in args.robot:
        try:
            load_robot(robot)
        except RobotError as err:
            raise fail("--robot", str(err)) from None
    try:
        goals = parse_goals(args.goals, (r_min, r_max), args.seed)
    except GoalsError as err:
        raise fail("--goals", str(err)) from None
    axes = {name: list(dict.fromkeys(getattr(args, "controllers" if name == "controller" else name)))
            for name in AXES}  # fmt: skip
    try:
        base = RunSpec(robot=args.robot[0], scenario=args.scenario, duration=args.duration, sim_dt=args.sim_dt,
                       integrator=args.integrator, torque_limits=args.torque_limits,
                       qp_torque_limits=args.qp_torque_limits)  # fmt: skip
        return build_tasks(base, goals, axes, args.seed)
    except SpecError as err:
        raise fail(err.option, str(err)) from None


class Progress:
    """`sweep: 12/40 runs (1 error), 3.1 runs/s, ETA 0:09` on stderr: redrawn in place on a terminal, a line
    every 10 s otherwise."""

    def __init__(self, total: int, done: int, stream: TextIO = sys.stderr, quiet: bool = False) -> None:
        self.total, self.done, self.errors, self.new = total, done, 0, 0
        self.stream, self.quiet = stream, quiet
        self.tty = stream.isatty()
        self.start = self._last = time.perf_counter()
        self.end: float | None = None  # set when the runs are over

    def elapsed(self) -> float:
        return (self.end if self.end is not None else time.perf_counter()) - self.start

    def rate(self) -> float:
        """Runs finished by this sweep per wall second since the workers were ready."""
        elapsed = self.elapsed()
        return self.new / elapsed if elapsed > 0 else 0.0

    def add(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.errors += row.get("status") != "ok"
        now = time.perf_counter()
        if now - self._last >= (0.2 if self.tty else 10.0) or self.done == self.total:
            self._last = now
            self.draw()

    def line(self) -> str:
        rate = self.rate()
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = "?" if not math.isfinite(left) else f"{int(left // 60)}:{int(left % 60):02d}"
        errors = f" ({self.errors} error{'s' * (self.errors != 1)})" if self.errors else ""
        return f"sweep: {self.done}/{self.total} runs{errors}, {rate:.2f} runs/s, ETA {eta}"

    def draw(self) -> None:
        if not self.quiet:
            print(("\r" if self.tty else "") + self.line(), end="" if self.tty else "\n", file=self.stream, flush=True)

    def close(self) -> None:
        if not self.quiet and self.tty:
            print(file=self.stream)


def make_backend(args: argparse.Namespace, controllers: list[str]):
    """The local pool, or the Ray backend with `--ray`."""
    if args.ray is None:
        from .pool import LocalPool

        return LocalPool(args.workers, controllers)
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise fail("--ray", "Ray is not installed (pip install passivity-cbf[ray])")
    from .ray_pool import RayPool

    return RayPool(args.ray or os.environ.get("RAY_ADDRESS") or None, args.workers, controllers)


def write_outputs(store: RunStore, rows: list[dict[str, Any]], n_worst: int) -> str:
    """runs.parquet, report.md and sweep.rrd from every row in the directory; returns the report."""
    from ... import telemetry

    store.export_parquet(rows)
    text = report.markdown(rows, n_worst)
    (store.directory / REPORT).write_text(text)
    telemetry.write_goal_map(store.directory / RRD, goal_points(rows))
    return text


SEVERITY = {"held": 0, "error": 1, "violated": 2, "diverged": 3}


def goal_points(rows: list[dict[str, Any]]) -> dict[str, list[tuple[tuple[float, float, float], str, str]]]:
    """{controller: [(goal position, outcome, label), ...]} for the goal map: one point per goal and
    controller, with the worst outcome over that goal's runs (other axes: ε, rates, pushes), labelled
    with the count of each outcome."""
    by_goal: dict[str, dict[tuple, list[str]]] = {}
    for r in rows:
        goals = by_goal.setdefault(str(r.get("spec.controller")), {})
        goals.setdefault(tuple(r["spec.goal_position"]), []).append(report.outcome(r))
    points: dict[str, list] = {}
    for controller, goals in by_goal.items():
        for position, outcomes in goals.items():
            counts = ", ".join(f"{o} {outcomes.count(o)}" for o in SEVERITY if o in outcomes)
            points.setdefault(controller, []).append((position, max(outcomes, key=SEVERITY.get), counts))
    return points


def log_invocation(directory: Path, argv: list[str], tasks: int, todo: int, backend: str | None) -> None:
    """Append this invocation (command line, time, host, counts) to DIR/invocations.jsonl: a study's
    provenance, since one directory may be filled by several resumed or extended sweeps."""
    entry = {"argv": argv, "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
             "host": socket.gethostname(), "tasks": tasks, "to_run": todo, "backend": backend}  # fmt: skip
    with open(directory / INVOCATIONS, "a", encoding="utf-8") as f:
        f.write(json.dumps(entry) + "\n")


def cmd_sweep(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """The `sweep` command; `argv` (its arguments, for the provenance log) defaults to sys.argv[1:]."""
    tasks = tasks_from_args(args)
    if args.out.exists() and not args.out.is_dir():
        raise fail("--out", f"{args.out} is not a directory")
    store = RunStore(args.out)
    try:
        store.directory.mkdir(parents=True, exist_ok=True)
        rows = store.load()
    except OSError as err:
        raise fail("--out", f"cannot use {args.out}: {err.strerror or err}") from None
    if args.retry_errors:
        keys = {t.key for t in tasks}
        kept = [r for r in rows if r.get("status") == "ok" or r["key"] not in keys]
        if len(kept) < len(rows):
            print(f"sweep: retrying {len(rows) - len(kept)} runs recorded as errors", file=sys.stderr)
            store.rewrite(kept)
            rows = kept
    done = {r["key"] for r in rows}
    todo = [t for t in tasks if t.key not in done]
    print(f"sweep: {len(tasks)} runs, {len(tasks) - len(todo)} already in {store.path}, {len(todo)} to go",
          file=sys.stderr)  # fmt: skip
    stopping = 0  # the signal that asked to stop (Ctrl-C's SIGINT, or SIGTERM: the workers stop with the sweep)

    def on_stop(signum, frame) -> None:
        nonlocal stopping
        if not stopping:
            print("\nsweep: stopping (finished runs are kept; run the same command to resume)", file=sys.stderr)
        stopping = stopping or signum

    for robot in dict.fromkeys(t.spec.robot for t in todo):  # here, once, rather than in every worker at its first run
        ensure_compiled(quiet=args.quiet, robot=robot)
    backend = make_backend(args, list(dict.fromkeys(t.spec.controller for t in todo))) if todo else None
    log_invocation(store.directory, sys.argv[1:] if argv is None else argv, len(tasks), len(todo),
                   backend.name if backend else None)  # fmt: skip
    previous = {sig: signal.signal(sig, on_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    finished = True
    progress = Progress(len(tasks), len(tasks) - len(todo), quiet=args.quiet)
    if backend is not None:
        try:
            backend.start()
            progress.start = time.perf_counter()

            def on_row(row: dict[str, Any]) -> None:
                store.append(row)
                rows.append(row)
                progress.add(row)

            finished = backend.run(todo, on_row, stop=lambda: bool(stopping)) and not stopping
            progress.end = time.perf_counter()
        finally:
            backend.close()
            store.close()
            progress.close()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    else:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    text = write_outputs(store, rows, args.worst)
    print(text)
    print(f"sweep: {progress.new} runs in {progress.elapsed():.1f} s ({progress.rate():.2f} runs/s"
          f" on {backend.name if backend else 'nothing'}); results in {store.directory}",
          file=sys.stderr)  # fmt: skip
    return 0 if finished else 128 + (stopping or signal.SIGINT)
