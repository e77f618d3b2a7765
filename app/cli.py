"""The `passivity-cbf` command: `run` (headless experiment), `sweep` (many runs), `serve` (the web app),
`bench` (speed), `paper` (the paper's experiment for the four controllers: figures, table, recording).

Bad input exits with code 2 and one line on stderr naming the option; never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from controllers import CONTROLLER_NAMES, Params

from .usage import DEFAULT_LIVE_EVERY, DEFAULT_RERUN_MEMORY, UsageError, check_writable, fail
from .warmup import ensure_compiled
from .world.plant import TORQUE_LIMIT_SETS, PlantOptions
from .world.robots import DEFAULT_ROBOT, SCENARIO_NAMES, robot_names
from .world.sim import INTEGRATORS

if TYPE_CHECKING:
    from .studies.experiment import Push
    from .studies.runspec import RunSpec


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse would print the usage too)
        raise UsageError(f"{self.prog}: error: {message}")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


_finite.__name__ = "finite number"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="passivity-cbf", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="simulate one controller headless and summarise the run")
    run.add_argument("--controller", choices=CONTROLLER_NAMES, help="default proposed")
    run.add_argument("--scenario", choices=SCENARIO_NAMES, default="paper")
    _add_robot_option(run)
    run.add_argument("--goal", nargs=3, type=_finite, metavar=("X", "Y", "Z"), help="goal position, m (base frame)")
    run.add_argument("--goal-rpy", nargs=3, type=_finite, metavar=("R", "P", "Y"), help="goal roll-pitch-yaw, rad")
    _add_param_options(run)
    _add_plant_options(run)
    run.add_argument("--duration", type=_finite, default=10.0, help="simulated time, s (default 10)")
    run.add_argument("--control-rate", type=_finite, default=1000.0, help="control rate, Hz (default 1000)")
    run.add_argument("--sim-dt", type=_finite, default=0.001, help="largest plant step, s (default 0.001)")
    from .studies.runspec import RunSpec

    _add_integrator_option(run, RunSpec.integrator)
    run.add_argument("--push", nargs="+", type=_finite, action="append", metavar="T FX FY FZ [DURATION]",
                     help="a world-frame force (N) on the tool from simulated time T (s) for DURATION s "
                          "(default 0.2); repeatable")  # fmt: skip
    run.add_argument("--drag", nargs="+", type=_finite, action="append", metavar="T DX DY DZ [MAX_N [RAMP HOLD]]",
                     help="the mouse spring on the last link: grabbed at the tool at simulated time T (s), its target "
                          "moved by (DX, DY, DZ) m over RAMP s (default 0.3), held HOLD s (default 1), force capped "
                          "at MAX_N (default 150); repeatable")  # fmt: skip
    run.add_argument("--compare", action="store_true",
                     help="run all four controllers from the same start (instead of --controller) and print the "
                          "paper's table; --summary then holds one summary per controller, --record all four")  # fmt: skip
    run.add_argument("--record", type=Path, metavar="FILE.rrd", help="write a Rerun recording")
    run.add_argument("--summary", type=Path, metavar="FILE.json", help="write the run summary as JSON")
    run.add_argument("--quiet", action="store_true", help="no progress lines on stderr")

    paper = sub.add_parser("paper", help="the paper's experiment for the four controllers: figures, table, .rrd")
    paper.add_argument("--out", type=Path, required=True, metavar="DIR",
                       help="writes DIR/paper.png, paper.svg, table.md, summary.json and paper.rrd")  # fmt: skip
    paper.add_argument("--duration", type=_finite, default=10.0, help="simulated time, s (default 10, the paper's)")
    paper.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    _add_robot_option(paper)

    serve = sub.add_parser("serve", help="the web app: live simulation, viser UI, Rerun plots")
    serve.add_argument("--host", default="127.0.0.1", help="address every server binds (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8080, help="viser port (default 8080)")
    serve.add_argument("--rerun-grpc-port", type=int, default=9876)
    serve.add_argument("--rerun-web-port", type=int, default=9090)
    serve.add_argument("--no-rerun", action="store_true", help="no live Rerun stream or viewer")
    serve.add_argument("--rerun-memory", default=DEFAULT_RERUN_MEMORY, metavar="SIZE",
                       help="history the Rerun proxy keeps for late viewers, e.g. 100MB, 1GiB, 5%% of RAM "
                            "(default %(default)s, minutes of the stream; newest data is sent first)")
    serve.add_argument("--scenario", choices=SCENARIO_NAMES, default="paper")
    _add_robot_option(serve)
    serve.add_argument("--controller", choices=CONTROLLER_NAMES, default="proposed")
    serve.add_argument("--compare", action="store_true",
                       help="start in compare mode: the four controllers side by side on one goal (the page's "
                            "Compare toggle); --controller is then the selected arm")
    serve.add_argument("--recordings-dir", type=Path, default=Path("recordings"))
    serve.add_argument("--control-rate", type=_finite, default=1000.0, help="control rate, Hz (default 1000)")
    _add_integrator_option(serve, INTEGRATORS[0])  # Euler: four arms at 1 kHz need the cheaper step (compare)
    serve.add_argument("--live-every", type=int, default=DEFAULT_LIVE_EVERY, choices=range(1, 101), metavar="N",
                       help="stream every Nth tick live to Rerun (default %(default)s; recordings keep every tick)")

    from .studies.sweep.command import add_parser as add_sweep_parser

    add_sweep_parser(sub, _finite)

    bench = sub.add_parser("bench", help="time the controllers against the floor of their pinocchio and piqp calls")
    bench.add_argument("--states", type=int, default=400, help="states replayed along the paper trajectory")
    bench.add_argument("--repeat", type=int, default=5, help="timed passes over the states")
    bench.add_argument("--closed-loop-s", type=_finite, default=5.0, help="simulated s per throughput run")
    bench.add_argument("--sweep-runs", type=int, default=16, help="runs in the sweep-throughput measurement")
    bench.add_argument("--sweep-run-s", type=_finite, default=2.0, help="simulated s per sweep-throughput run")
    bench.add_argument("--json", type=Path, metavar="FILE", help="write all results as JSON")
    _add_robot_option(bench)
    return parser


def _add_robot_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default=DEFAULT_ROBOT, metavar="NAME|PATH",
                        help=f"the arm: {', '.join(robot_names())} (assets/), or a folder (or MJCF file) with a "
                             f"robot.toml beside it (default {DEFAULT_ROBOT})")  # fmt: skip


def _add_param_options(parser: argparse.ArgumentParser) -> None:
    defaults = Params()
    parser.add_argument("--epsilon", type=_finite, default=defaults.epsilon, help="manipulability bound ε")
    parser.add_argument("--w1", type=_finite, default=defaults.w1, help="weight of ‖u_r − u_nom‖²")
    parser.add_argument("--w2", type=_finite, default=defaults.w2, help="weight of the task residual ‖r‖²")
    parser.add_argument("--kp-ref", type=_finite, default=defaults.kp_ref, help="reference PD stiffness K_P^ref, 1/s²")
    parser.add_argument("--kd-ref", type=_finite, default=defaults.kd_ref, help="reference PD damping K_D^ref, 1/s")


def _add_integrator_option(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument("--integrator", choices=INTEGRATORS, default=default,
                        help=f"how MuJoCo steps the plant (default {default}): fourth-order Runge-Kutta, whose "
                             "integration error stays below what the passivity ledger resolves, or semi-implicit "
                             "Euler, a closed-loop tick ~1.3× cheaper, whose 1 ms step puts up to ~50 µJ into "
                             "the ledger")  # fmt: skip


def _add_plant_options(parser: argparse.ArgumentParser) -> None:
    """Model error and torque limits of the simulated plant only (the controller's model is unchanged)."""
    parser.add_argument("--payload", type=_finite, default=0.0, metavar="KG", help="point mass at the tool site, kg")
    parser.add_argument("--joint-damping", type=_finite, default=0.0, metavar="D",
                        help="viscous damping on every joint, N·m·s/rad")  # fmt: skip
    parser.add_argument("--joint-friction", type=_finite, default=0.0, metavar="F",
                        help="dry friction on every joint, N·m")  # fmt: skip
    parser.add_argument("--torque-limits", choices=TORQUE_LIMIT_SETS, default=None,
                        help="clamp the plant's motors at these actuators' torque limits")  # fmt: skip
    parser.add_argument("--qp-torque-limits", action="store_true",
                        help="the QP controllers keep |τ| within the MJCF's motor limits (QP rows; relaxed when infeasible)")  # fmt: skip


def _pushes(args: argparse.Namespace) -> tuple[Push, ...]:
    from .studies.experiment import Push

    pushes = []
    for values in args.push or ():
        if len(values) not in (4, 5):
            raise fail("--push", f"expects T FX FY FZ [DURATION], got {len(values)} numbers")
        pushes.append(Push(values[0], tuple(values[1:4]), *values[4:]))
    return tuple(pushes)


def _drags(args: argparse.Namespace) -> tuple:
    from .studies.experiment import Drag

    drags = []
    for values in args.drag or ():
        if len(values) not in (4, 5, 7):
            raise fail("--drag", f"expects T DX DY DZ [MAX_N [RAMP HOLD]], got {len(values)} numbers")
        drags.append(Drag(values[0], tuple(values[1:4]), *values[4:]))
    return tuple(drags)


def run_spec(args: argparse.Namespace) -> RunSpec:
    """The RunSpec that `run`'s options describe; UsageError naming the option if one is invalid."""
    from .studies.runspec import RunSpec, SpecError

    if getattr(args, "compare", False) and args.controller is not None:
        raise fail("--compare", "runs all four controllers: drop --controller")
    try:
        return RunSpec(controller=args.controller or "proposed", scenario=args.scenario, robot=args.robot,
                       goal_position=args.goal,
                       goal_rpy=args.goal_rpy, epsilon=args.epsilon, w1=args.w1, w2=args.w2, kp_ref=args.kp_ref,
                       kd_ref=args.kd_ref, duration=args.duration, control_rate=args.control_rate,
                       sim_dt=args.sim_dt, integrator=args.integrator, pushes=_pushes(args), drags=_drags(args),
                       payload_kg=args.payload,
                       joint_damping=args.joint_damping, joint_friction=args.joint_friction,
                       torque_limits=args.torque_limits,
                       qp_torque_limits=args.qp_torque_limits)  # fmt: skip
    except SpecError as err:
        raise fail(err.option, str(err)) from None


def cmd_run(args: argparse.Namespace) -> int:
    from .studies import runspec
    from . import telemetry

    spec = run_spec(args)
    for option, path in (("--summary", args.summary), ("--record", args.record)):
        if path is not None:
            check_writable(path, option)
    ensure_compiled(quiet=args.quiet, robot=spec.robot)
    if args.compare:
        return _run_compare(spec, args)
    session = spec.session()
    epsilon = spec.epsilon

    warn_sampling(session)
    recs, buffer = [], telemetry.TickBuffer(block=500)
    if args.record is not None:
        recs.append(telemetry.file_recording(args.record))
        telemetry.log_event(recs, 0.0, f"run: {spec.controller} on {spec.scenario}, ε = {epsilon}")

    def on_tick(tick) -> None:
        if recs and buffer.add(tick, epsilon):
            buffer.flush(recs)

    def on_progress(sim_s: float, wall_s: float) -> None:
        if not args.quiet:
            print(f"run: {sim_s:6.2f} / {spec.duration:.2f} s simulated ({100 * sim_s / spec.duration:3.0f} %), "
                  f"{wall_s:5.1f} s wall", file=sys.stderr, flush=True)  # fmt: skip

    summary = runspec.execute(spec, session=session, on_tick=on_tick, on_progress=on_progress)
    if recs:
        buffer.flush(recs)
        if summary["diverged"]:
            telemetry.log_event(recs, summary["diverged_at_s"], "diverged", level="ERROR")
        for rec in recs:
            rec.flush()
            rec.disconnect()
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary, indent=2) + "\n")
    print(format_summary(summary))
    return 0


def _compare_progress(quiet: bool, duration: float):  # noqa: ANN202
    def report(name: str, sim_s: float, wall_s: float) -> None:
        if not quiet:
            print(f"compare: {name:13s} {sim_s:6.2f} / {duration:.2f} s simulated, {wall_s:5.1f} s wall",
                  file=sys.stderr, flush=True)  # fmt: skip

    return report


def _run_compare(spec: RunSpec, args: argparse.Namespace) -> int:
    """`run --compare`: the four controllers, their table on stdout, one summary file and one recording."""
    from .studies.compare import paper_table, run_compare

    result = run_compare(spec, record=args.record, on_progress=_compare_progress(args.quiet, spec.duration))
    if args.summary is not None:
        args.summary.write_text(json.dumps(result.summaries, indent=2) + "\n")
    print(f"{spec.scenario}: {_conditions(spec)}\n")
    print(paper_table(result.summaries))
    return 0


def _conditions(spec: RunSpec) -> str:
    """How long, how fast and how the plant was stepped, for a table's heading."""
    integrator = {"euler": "Euler", "rk4": "RK4"}[spec.integrator]
    return (f"{spec.duration:g} s at {spec.control_rate:g} Hz, {integrator} plant steps of {spec.sim_dt * 1e3:g} ms, "
            f"ε = {spec.epsilon:g}")  # fmt: skip


def cmd_paper(args: argparse.Namespace) -> int:
    """`paper --out DIR`: the paper's experiment (its scenario and defaults) for the four controllers."""
    from .studies.compare import paper_table, run_compare
    from .studies.figures import write_paper_figures
    from .studies.runspec import RunSpec, SpecError

    try:
        spec = RunSpec(scenario="paper", robot=args.robot, duration=args.duration)
    except SpecError as err:
        raise fail(err.option, str(err)) from None
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise fail("--out", f"{out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise fail("--out", f"cannot create {out}: {err.strerror}") from None
    check_writable(out / "table.md", "--out")
    ensure_compiled(quiet=args.quiet, robot=spec.robot)
    result = run_compare(spec, record=out / "paper.rrd", on_progress=_compare_progress(args.quiet, spec.duration))
    table = paper_table(result.summaries)
    arm = "" if spec.robot == DEFAULT_ROBOT else f" on {spec.robot}"
    heading = f"The paper's experiment{arm}: `paper` scenario, {_conditions(spec)}"
    (out / "table.md").write_text(f"{heading}\n\n{table}\n")
    (out / "summary.json").write_text(json.dumps(result.summaries, indent=2) + "\n")
    figures = write_paper_figures(result, out, title=heading.replace("`", ""))
    print(table)
    print(f"\npaper: wrote {', '.join(str(p) for p in (*figures, out / 'table.md', out / 'summary.json', out / 'paper.rrd'))}")
    return 0


def warn_sampling(session) -> None:
    """On stderr, when the control rate is below the sampling-stability bound at the start state (DESIGN §5)."""
    from controllers.sampling import sampling_margin

    margin = sampling_margin(session.terms(), session.params, session.dt)
    if margin < 1.0:
        print(f"run: warning: at {session.control_rate:g} Hz eq. 9's damping (task or null-space) is sampled too "
              f"slowly at the start state (margin 2/(dt·s_max) = {margin:.2f} < 1, stable from "
              f"{session.control_rate / margin:.0f} Hz): "
              "unconstrained and damped_ls diverge; the QP controllers lower their damping to what the rate holds",
              file=sys.stderr)  # fmt: skip


def format_summary(s: dict) -> str:
    """A short human-readable summary of a run."""
    def num(x, fmt=".4g"):
        return "n/a" if x is None else format(x, fmt)

    status = f"DIVERGED at {s['diverged_at_s']:.3f} s ({s['divergence']})" if s["diverged"] else "bounded"
    t = s["step_time_us"]
    pushes = [f"  push {p['force_n']} N at {p['t_s']:g} s for {p['duration_s']:g} s"
              + ("" if p["started_at_s"] is not None else " (not reached)") for p in s.get("pushes", ())]  # fmt: skip
    return "\n".join([
        f"{s['controller']} on {s['scenario']}: {s['duration_s']:.3f} s simulated, {s['steps']} steps, {status}",
        f"  μ: min {num(s['min_mu'])} (ε = {s['epsilon']}), {s['steps_mu_below_eps']} steps below ε",
        f"  V: {num(s['v_start'])} → {num(s['v_end'])}, largest rise per step {num(s['max_v_increase'])}",
        f"  V̇: max {num(s['max_vdot'])}, {s['steps_vdot_positive']} steps with V̇ > 1e-6",
        f"  QP failures {s['qp_failures']}, fallback steps {s['fallback_steps']}, relaxed steps {s['relaxed_steps']}, "
        f"max |τ| {num(s['max_abs_tau'])} N·m, joint limit hit on {s['joint_limit_steps']} steps",
        f"  sampling margin: min {num(s['min_sampling_margin'], '.3g')} (below 1 the closed-form laws are unstable)",
        f"  passivity ledger: max L {num(s['max_passivity_margin'])} J ({num(s['max_passivity_margin_rel'])} of the "
        f"energy in play), max |S| {num(s['max_abs_supplied_energy'])} J",
        f"  plant: {PlantOptions(**s['plant']).describe()}; torque saturated on {s['saturated_steps']} steps; "
        f"{s['integrator']} steps of {s['sim_dt_s'] * 1e3:g} ms",
        f"  max joint speed {num(s['max_joint_speed'], '.3g')} rad/s, max kinetic energy {num(s['max_kinetic_energy'], '.3g')} J; "
        f"external-force estimate error {num(s['max_external_force_estimate_error'], '.3g')} N",
        f"  μ ≥ 0.98 ε from {num(s['mu_settled_after_s'], '.3g')} s on ({num(s['mu_recovery_s'], '.3g')} s after the last "
        f"disturbance); min μ while pushed or dragged {num(s['min_mu_disturbed'])}",
        f"  goal error {num(s['final_goal_position_error_m'])} m, reference error "
        f"{num(s['final_reference_position_error_m'])} m (at most {num(s['max_reference_gap_m'])} m from the tool)",
        f"  step time: median {num(t['median'], '.0f')} µs, p99 {num(t['p99'], '.0f')} µs, max {num(t['max'], '.0f')} µs",
        *pushes,
        *[f"  drag by {d['offset_m']} m at {d['t_s']:g} s (≤ {d['max_force_n']:g} N, {d['ramp_s']:g} s + {d['hold_s']:g} s)"
          + ("" if d["started_at_s"] is not None else " (not reached)") for d in s.get("drags", ())],
    ])  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "run":
            return cmd_run(args)
        if args.command == "sweep":
            from .studies.sweep.command import cmd_sweep

            return cmd_sweep(args, sys.argv[1:] if argv is None else argv)
        if args.command == "serve":
            from .web.server import serve

            return serve(args)
        if args.command == "paper":
            return cmd_paper(args)
        from .studies.bench import main as bench_main

        return bench_main(args)
    except UsageError as err:
        print(str(err), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("passivity-cbf: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
