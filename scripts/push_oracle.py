"""What foresight of a push buys within the motors: the lowest peak joint speed that a torque program which knows
the push could reach from a sweep run's own state at the push's start.

For each selected run of a sweep (one push each), the run is replayed up to the push; from that state MuJoCo
rolls the arm out over the push and `--tail` s after it under two programs: the controller's own torques, and
a brake that knows the push's force (each tick the torque within the motors' box that minimises the largest
joint speed one tick on, under MuJoCo's inertia, bias and the push's joint torque at that state; no task, no
barrier). From each, sequential linear programming improves a piecewise-constant correction (one value per
joint every `--segment` ticks), keeping every torque inside the box, to lower the peak |v_i| over the window,
knowing the push for its whole duration. Each step's sensitivities are finite differences of the rollout itself,
which steps the run's own plant (`Sim`: its integrator, the push at the tool point, the motors' clamp), so what it
finds is a torque program the simulated arm really follows. A local optimum from two starts: a peak it does not bring below a bound is no
proof that none can.

`--planner causal` asks instead what lookahead buys without foresight: a receding-horizon planner that every
`--every` ticks knows only the state and the push's force at that moment, assumes the force persists over the
next `--horizon` ticks, plans them by the same linear programming (`--iterations` steps, from its last plan) and
applies the plan's first `--every` ticks. Prints one JSON line per run and a summary.

    scripts/python scripts/push_oracle.py SWEEP_DIR [--controller proposed] [--over 20] [--limit N] [--shard I/N]
    scripts/python scripts/push_oracle.py SWEEP_DIR --planner causal --iterations 8 [--held]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import linprog

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from app.studies.runspec import RunSpec
from app.studies.sweep.worker import spec_of
from app.world.session import Session


@dataclass
class PushWindow:
    """The run at its push: the plant's state at the push's start, then over the window the controller's applied
    torques and the joint velocities after each tick (controller joint order, one row a tick), as the run had them."""

    session: Session
    state: tuple[np.ndarray, np.ndarray, np.ndarray, float]  # qpos, qvel, act, time (MuJoCo's full state)
    torques: np.ndarray
    speeds: np.ndarray
    push_ticks: int
    force: np.ndarray

    @property
    def peak(self) -> float:
        return float(np.abs(self.speeds).max())


def push_window(spec: RunSpec, tail: float) -> PushWindow:
    """Replay `spec` up to its first push and on over the push and `tail` s after it."""
    push = spec.pushes[0]
    session = spec.session()
    if session.substeps != 1:
        raise SystemExit("push_oracle: one plant step a tick only (--sim-dt equal to the control period)")
    half_tick = 0.5 / session.control_rate
    while session.time + half_tick < push.t:
        session.tick()
    d = session.sim.data
    state = (d.qpos.copy(), d.qvel.copy(), d.act.copy(), float(d.time))
    session.request(push=np.array(push.force, dtype=float), push_duration=push.duration)
    torques, speeds = [], []
    for _ in range(round((push.duration + tail) * session.control_rate)):
        if session.tick().diverged:
            break
        torques.append(session.sim.applied.copy())
        speeds.append(session.sim.state()[1])
    return PushWindow(session, state, np.array(torques), np.array(speeds), round(push.duration * session.control_rate),
                      np.array(push.force, dtype=float))  # fmt: skip


class Rollout:
    """The run's own plant (the session's `Sim`) from the window's state under a torque program, the push on the
    push's ticks; returns every tick's joint velocities."""

    def __init__(self, window: PushWindow) -> None:
        self.sim = sim = window.session.sim
        self.model, self.data = sim.model, sim.data
        self.window = window
        self.dofs = sim.map.dof
        self.site = sim.model.site(window.session.description.tool_site).id
        self.limits = sim.plant_config.torque_limits

    def speeds(self, torques: np.ndarray) -> np.ndarray:
        return self._run(lambda k: torques[k], torques.shape[0])[1]

    def end_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The plant's state after the last `speeds` or `brake` call."""
        d = self.data
        return d.qpos.copy(), d.qvel.copy(), d.act.copy(), float(d.time)

    def brake(self) -> np.ndarray:
        """The push-aware brake's torques over the window (see the module docstring)."""
        return self._run(self._brake_torque, self.window.torques.shape[0])[0]

    def _run(self, torque_at, n: int) -> tuple[np.ndarray, np.ndarray]:
        sim, d, w = self.sim, self.data, self.window
        mujoco.mj_resetData(self.model, d)
        d.qpos[:], d.qvel[:], d.act[:], d.time = w.state
        mujoco.mj_forward(self.model, d)
        torques, speeds = np.empty((n, self.dofs.shape[0])), np.empty((n, self.dofs.shape[0]))
        sim.set_push(w.force if w.push_ticks > 0 else np.zeros(3))
        for k in range(n):
            if k == w.push_ticks:
                sim.set_push(np.zeros(3))
            torques[k] = tau = torque_at(k)
            sim.set_torque(tau)
            sim.step(1)
            speeds[k] = sim.state()[1]
        sim.set_push(np.zeros(3))
        return torques, speeds

    def _brake_torque(self, k: int) -> np.ndarray:
        """min t s.t. |v + h M⁻¹(τ + τ_push − bias)| ≤ t, |τ| ≤ τ_max, at the current state (h one tick)."""
        m, d, dofs = self.model, self.data, self.dofs
        M = np.empty((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac, None, self.site)
        force = self.window.force if k < self.window.push_ticks else np.zeros(3)
        bias = (d.qfrc_bias - d.qfrc_passive - jac.T @ force)[dofs]
        A = m.opt.timestep * np.linalg.inv(M[np.ix_(dofs, dofs)])
        v0 = d.qvel[dofs] - A @ bias
        n = dofs.shape[0]
        ones = np.ones((n, 1))
        res = linprog(np.r_[np.zeros(n), 1.0], A_ub=np.block([[A, -ones], [-A, -ones]]), b_ub=np.r_[-v0, v0],
                      bounds=[(-lim, lim) for lim in self.limits] + [(0.0, None)], method="highs")  # fmt: skip
        return res.x[:n] if res.status == 0 else np.zeros(n)


def improve(rollout: Rollout, base: np.ndarray, segment: int, iterations: int,
            every: int = 2) -> tuple[np.ndarray, float, int]:  # fmt: skip
    """Sequential LP on min max_k,i |v_k,i| over a correction z (one row per `segment` ticks) to the torque
    program `base`, within the box and a trust region; returns (the torques, their peak, iterations accepted)."""
    n, nu = base.shape
    n_seg = -(-n // segment)
    lo = np.array([(-rollout.limits - base[i * segment : (i + 1) * segment]).max(axis=0) for i in range(n_seg)])
    hi = np.array([(rollout.limits - base[i * segment : (i + 1) * segment]).min(axis=0) for i in range(n_seg)])
    program = lambda z: base + np.repeat(z.reshape(n_seg, nu), segment, axis=0)[:n]
    sampled = [k for k in range(n) if k % every == every - 1 or k == n - 1]
    z = np.zeros(n_seg * nu)
    V = rollout.speeds(program(z))
    best, rho, accepted, step = float(np.abs(V).max()), 0.3, 0, 1e-3
    for _ in range(iterations):
        grad = np.empty((len(sampled) * nu, z.shape[0]))
        for c in range(z.shape[0]):
            dz = z.copy()
            h = step if dz[c] + step <= hi.flat[c] else -step
            dz[c] += h
            grad[:, c] = ((rollout.speeds(program(dz))[sampled] - V[sampled]) / h).ravel()
        v = V[sampled].ravel()
        ones = np.ones((v.shape[0], 1))
        bounds = [(max(a - x, -rho), min(b - x, rho)) for x, a, b in zip(z, lo.flat, hi.flat)] + [(0.0, None)]
        res = linprog(np.r_[np.zeros(z.shape[0]), 1.0], A_ub=np.block([[grad, -ones], [-grad, -ones]]),
                      b_ub=np.concatenate([-v, v]), bounds=bounds, method="highs")  # fmt: skip
        if res.status == 0:
            z_new = np.clip(z + res.x[:-1], lo.ravel(), hi.ravel())
            V_new = rollout.speeds(program(z_new))
            if np.abs(V_new).max() < best - 1e-4:
                z, V, best, accepted = z_new, V_new, float(np.abs(V_new).max()), accepted + 1
                rho = min(1.5 * rho, 40.0)
                continue
        rho *= 0.4
        if rho < 0.02:
            break
    return program(z), best, accepted


def replan(window: PushWindow, horizon: int, every: int, segment: int, iterations: int) -> float:
    """The causal planner's peak joint speed over the window (see the module docstring); its first plan starts
    from the controller's torques."""
    n, push_ticks = window.torques.shape[0], window.push_ticks
    plan = np.vstack([window.torques, np.repeat(window.torques[-1:], horizon, axis=0)])[:horizon]
    state, peak = window.state, 0.0
    for t0 in range(0, n, every):
        pushing = t0 < push_ticks  # what the planner knows: the push acts now (its force), or not
        seen = PushWindow(window.session, state, plan, np.zeros_like(plan), horizon if pushing else 0, window.force)
        plan = improve(Rollout(seen), plan, segment, iterations)[0]
        steps = min(every, n - t0)
        actual = PushWindow(window.session, state, plan[:steps], np.zeros((steps, plan.shape[1])),
                            max(0, push_ticks - t0), window.force)  # fmt: skip
        plant = Rollout(actual)
        peak = max(peak, float(np.abs(plant.speeds(plan[:steps])).max()))
        state = plant.end_state()
        plan = np.vstack([plan[every:], np.repeat(plan[-1:], every, axis=0)])
    return peak


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a sweep's results directory (its runs.jsonl)")
    p.add_argument("--controller", default="proposed")
    p.add_argument("--over", type=float, default=20.0, help="only runs whose max joint speed exceeds this, rad/s")
    p.add_argument("--held", action="store_true", help="the runs at or below --over instead")
    p.add_argument("--limit", type=int, default=None, help="at most this many runs")
    p.add_argument(
        "--shard", default="0/1", metavar="I/N", help="every N-th selected run from the I-th (parallel jobs)"
    )
    p.add_argument("--tail", type=float, default=0.03, help="window after the push's end, s (default 0.03)")
    p.add_argument("--segment", type=int, default=10, help="ticks per torque segment (default 10)")
    p.add_argument("--iterations", type=int, default=40, help="linear programs per plan (default 40)")
    p.add_argument("--planner", choices=("oracle", "causal"), default="oracle")
    p.add_argument("--horizon", type=int, default=100, help="the causal planner's horizon, ticks (default 100)")
    p.add_argument("--every", type=int, default=10, help="the causal planner replans every this many ticks")
    args = p.parse_args(argv)
    rows = [json.loads(line) for line in (args.sweep / "runs.jsonl").open()]
    rows = [r for r in rows if r.get("status") == "ok" and r.get("spec.controller") == args.controller
            and len(r.get("pushes") or []) == 1 and (r["max_joint_speed"] > args.over) != args.held][: args.limit]  # fmt: skip
    shard, shards = (int(x) for x in args.shard.split("/"))
    rows = rows[shard::shards]
    results = []
    for i, row in enumerate(rows, 1):
        start = time.perf_counter()
        window = push_window(spec_of(row), args.tail)
        result = {"key": row["key"], "run_peak": window.peak}
        if args.planner == "causal":
            result["planner_peak"] = replan(window, args.horizon, args.every, args.segment, args.iterations)
        else:
            rollout = Rollout(window)
            brake = rollout.brake()
            result["brake_peak"] = float(np.abs(rollout.speeds(brake)).max())
            for name, base in (("controller", window.torques), ("brake", brake)):
                torques, peak, accepted = improve(rollout, base, args.segment, args.iterations)
                result[f"from_{name}"] = {
                    "peak": peak,
                    "accepted_steps": accepted,
                    "mean_change_of_limit": float((np.abs(torques - base) / rollout.limits).mean()),
                }
            result["planner_peak"] = min(result["from_controller"]["peak"], result["from_brake"]["peak"])
        result["wall_s"] = time.perf_counter() - start
        results.append(result)
        print(json.dumps(result), flush=True)
        print(f"push_oracle: {i}/{len(rows)} runs", file=sys.stderr)
    if results:
        bound = 20.0
        summary = {"planner": args.planner, "runs": len(results),
                   "run_peak_at_most_20": sum(r["run_peak"] <= bound for r in results),
                   "planner_peak_at_most_20": sum(r["planner_peak"] <= bound for r in results),
                   "median_run_peak": statistics.median(r["run_peak"] for r in results),
                   "median_planner_peak": statistics.median(r["planner_peak"] for r in results)}  # fmt: skip
        if args.planner == "oracle":
            summary["brake_peak_at_most_20"] = sum(r["brake_peak"] <= bound for r in results)
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
