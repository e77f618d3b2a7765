"""`passivity-cbf sweep` with real runs on a real process pool: rows, resume after SIGKILL, Ctrl-C, a worker
that dies hard, the report recomputed from the rows, a worst run reproduced alone by its `run` command."""

from __future__ import annotations

import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from rerun.chunk import RrdReader

from app.cli import build_parser, main
from app.studies.runspec import RunSpec
from app.studies.sweep import report
from app.studies.sweep.axes import MIN_GOAL_Z, SHELL_CENTRE, GoalsError, Task, file_goals, grid_goals, random_goals
from app.studies.sweep.command import tasks_from_args
from app.studies.sweep.pool import LocalPool
from app.studies.sweep.worker import CRASH_ENV, run_task, spec_of
from controllers import CONTROLLER_NAMES

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["--duration", "0.5", "--quiet"]


def cli(*args: str, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, **kwargs)  # fmt: skip


def rows_of(directory: Path) -> list[dict]:
    return [json.loads(line) for line in (directory / "runs.jsonl").read_text().splitlines()]


def keys_of(*args: str) -> list[str]:
    return [t.key for t in tasks_from_args(build_parser().parse_args(["sweep", *args]))]


def mu_held(row: dict) -> bool:
    """The report's μ check on an undisturbed row: on every step, or from 0.5 s on where the run starts below
    0.98 ε (ε = 0.05 here: the reachable start's μ is 0.039)."""
    if row["mu_start"] >= 0.98 * row["epsilon"]:
        return row["min_mu"] >= 0.98 * row["epsilon"]
    return row["mu_settled_after_s"] <= 0.5 and row["mu_settled_after_s"] < row["duration_s"]


@pytest.fixture(scope="module")
def sweep8(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess, list[str]]:
    """A real sweep: 2 random goals × 4 controllers × 2 ε, 0.5 s each, on 2 worker processes."""
    out = tmp_path_factory.mktemp("sweep") / "study"
    args = ["--out", str(out), "--goals", "random:2", "--seed", "3", "--epsilon", "0.03", "0.05", "--workers", "2",
            *SHORT]  # fmt: skip
    result = cli("sweep", *args)
    return out, result, keys_of(*args)


def test_sweep_writes_one_row_per_run_from_two_workers(sweep8) -> None:
    out, result, keys = sweep8
    assert result.returncode == 0, result.stderr
    rows = rows_of(out)
    assert len(keys) == 16 and sorted(r["key"] for r in rows) == sorted(keys)
    assert all(r["status"] == "ok" and r["error"] is None and r["attempts"] == 1 for r in rows)
    assert {r["controller"] for r in rows} == set(CONTROLLER_NAMES)
    assert all((r["steps"] == 500 or r["diverged"]) and r["run_key"] == r["key"] for r in rows)  # this branch ran
    assert len({r["worker.pid"] for r in rows}) == 2 and os.getpid() not in {r["worker.pid"] for r in rows}
    assert all(r["spec.goal_position"] == r["goal_position_m"] and r["worker.code"] == str(ROOT) for r in rows)
    assert "step_time_us.median" in rows[0] and "params.epsilon" in rows[0] and rows[0]["pushes"] == []
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert sorted(r["key"] for r in table) == sorted(keys)
    by_key = {r["key"]: r for r in table}
    for r in rows:
        assert by_key[r["key"]]["min_mu"] == r["min_mu"] and by_key[r["key"]]["spec.pushes"] == []
    assert "runs/s" in result.stderr
    (invocation,) = [json.loads(line) for line in (out / "invocations.jsonl").read_text().splitlines()]
    assert invocation["argv"][:3] == ["sweep", "--out", str(out)] and invocation["to_run"] == 16


def test_sweep_rrd_has_each_controllers_goals_coloured_by_worst_outcome(sweep8) -> None:
    out, _, _ = sweep8
    points: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(out / "sweep.rrd").stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.split(":")[-1] in ("positions", "centers", "colors"):
                column = points.setdefault(chunk.entity_path.strip("/"), {}).setdefault(name.split(":")[-1], [])
                column.extend(batch.column(name).to_pylist()[0])
    assert set(points) == {f"goals/{c}" for c in CONTROLLER_NAMES} | {"base"}
    green, amber, red = 0x28AA5AFF, 0xF0AA1EFF, 0xDC2828FF  # held, a guarantee failed, diverged (RGBA)
    rows = rows_of(out)
    for c in CONTROLLER_NAMES:
        drawn = {tuple(np.round(p, 5)): colour for p, colour in zip(points[f"goals/{c}"]["positions"],
                                                                  points[f"goals/{c}"]["colors"])}  # fmt: skip
        mine = [r for r in rows if r["controller"] == c]
        assert len(drawn) == 2 == len({tuple(r["spec.goal_position"]) for r in mine})
        for r in mine:
            runs = [m for m in mine if m["spec.goal_position"] == r["spec.goal_position"]]
            ok = [m["qp_failures"] == 0 and m["steps_vdot_positive"] == 0 and mu_held(m) for m in runs]
            worst = red if any(m["diverged"] for m in runs) else green if all(ok) else amber
            assert drawn[tuple(np.round(r["spec.goal_position"], 5))] == worst


def report_table(text: str, section: int = 2) -> dict[tuple[str, str], list[str]]:
    """A table of the report, by default its first (the guarantees; 5: disturbances and effort): {(controller, ε):
    cells}."""
    lines = text.split("\n\n")[section].splitlines()[2:]  # the title, the definition, then the table
    return {(c[0], c[1]): c for c in ([c.strip() for c in line.strip("|").split("|")] for line in lines)}


def test_report_numbers_recomputed_from_rows(sweep8) -> None:
    out, result, _ = sweep8
    text = (out / "report.md").read_text()
    assert text in result.stdout and "| controller | epsilon | runs |" in text  # split by ε: it has two values
    table = report_table(text)
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    assert set(table) == {(c, e) for c in CONTROLLER_NAMES for e in ("0.03", "0.05")}
    for (name, eps), cells in table.items():
        mine = [r for r in rows if r["controller"] == name and r["epsilon"] == float(eps)]
        held = {
            "qp": [r["qp_failures"] == 0 for r in mine],
            "vdot": [r["steps_vdot_positive"] == 0 for r in mine],
            "mu": [mu_held(r) for r in mine],
            "bounded": [not r["diverged"] for r in mine],
            "speed": [r["max_joint_speed"] <= 20 for r in mine],
            "passive": [r["max_passivity_margin_rel"] <= 1e-2 for r in mine],
        }
        held["all"] = [all(v) for v in zip(*held.values())]
        expected = [name, eps, str(len(mine)), "0", *(f"{100 * np.mean(v):.0f} %" for v in held.values()),
                    f"{statistics.median(r['min_mu'] for r in mine):.3g}", f"{min(r['min_mu'] for r in mine):.3g}",
                    f"{max(r['max_vdot'] for r in mine):.3g}",
                    f"{statistics.median(r['step_time_us.median'] for r in mine):.3g}"]  # fmt: skip
        assert len(mine) == 2 and cells == expected, (name, eps)
        effort = report_table(text, section=5)[(name, eps)]
        assert effort[-1] == f"{max(r['max_reference_gap_m'] for r in mine):.3g}", (name, eps)


def test_a_share_reads_100_percent_only_when_every_run_held() -> None:
    """199 of 200 printed "100 %" (and 1 of 2,000 "0 %"), hiding the run that missed; whole percents elsewhere."""
    assert [report._pct(x) for x in (1.0, 199 / 200, 1999 / 2000, 0.5, 1 / 2000, 0.0, math.nan)] == [
        "100 %", "99.5 %", "99.9 %", "50 %", "0.1 %", "0 %", "n/a"]


def test_a_start_outside_the_safe_set_holds_once_it_enters_it_within_half_a_second() -> None:
    """ε = 0.06 is above the reachable start's μ (0.039): the barrier keeps a safe set it starts outside of, so the
    report asks, as after a disturbance, μ ≥ 0.98 ε from 0.5 s on; a run that ends before μ gets there fails, and a
    start inside keeps the every-step check."""

    def row(epsilon: float, duration: float) -> dict:
        args = ["sweep", "--out", "unused", "--goals", "random:1", "--seed", "11", "--controllers", "proposed",
                "--epsilon", str(epsilon), "--duration", str(duration)]  # fmt: skip
        (task,) = tasks_from_args(build_parser().parse_args(args))
        return run_task(task)

    outside, short, inside = row(0.06, 1.0), row(0.06, 0.15), row(0.03, 1.0)
    for r in (outside, short):
        assert r["status"] == "ok" and r["mu_start"] < 0.98 * 0.06 and r["min_mu"] < 0.98 * 0.06
    assert 0.1 < outside["mu_settled_after_s"] <= 0.5 and report.checks(outside)["mu_ok"]
    assert short["mu_settled_after_s"] == pytest.approx(0.15) and not report.checks(short)["mu_ok"]
    assert inside["mu_start"] > 0.98 * 0.03 and report.checks(inside)["mu_ok"] == (inside["min_mu"] >= 0.98 * 0.03)


def baseline_table(text: str) -> dict[str, list[str]]:
    """The report's table of the cases another controller survives and proposed does not: {controller: cells}."""
    section = text.split("## Where another controller survives and proposed does not")[1].split("\n\n")
    return {c[0]: c for c in ([c.strip() for c in line.strip("|").split("|")] for line in section[2].splitlines()[2:])}


def test_report_counts_the_cases_another_controller_survives_and_proposed_does_not(sweep8) -> None:
    out, _, _ = sweep8
    rows = pq.read_table(out / "runs.parquet").to_pylist()

    def safe(r: dict) -> bool:  # undisturbed runs: bounded, joints ≤ 20 rad/s, μ held (`mu_held`)
        return not r["diverged"] and r["max_joint_speed"] <= 20 and mu_held(r)

    def case(r: dict) -> tuple:
        return tuple(r["spec.goal_position"]), r["epsilon"]

    def expected(rows: list[dict]) -> dict[str, list[str]]:
        proposed = {case(r): r for r in rows if r["controller"] == "proposed"}
        table = {}
        for name in sorted(set(CONTROLLER_NAMES) - {"proposed"}):
            mine = [r for r in rows if r["controller"] == name]
            lost = [r for r in mine if safe(r) and not safe(proposed[case(r)])]
            table[name] = [name, str(len(mine)), str(sum(map(safe, mine))), str(len(lost))]
        return table

    text = (out / "report.md").read_text()
    assert baseline_table(text) == expected(rows) and len(rows) == 16
    # The same rows with proposed's run of one case that standard_qp survives made to dip (a derived row, as a
    # real dip would read): the report counts it and lists that run with the command that reproduces it.
    survived = [case(r) for r in rows if r["controller"] == "standard_qp" and safe(r)]
    assert survived, "standard_qp survives none of the 4 cases: the test would not exercise a loss"
    dipped = next(r for r in rows if r["controller"] == "proposed" and case(r) == survived[0])
    dip = {"min_mu": 0.5 * dipped["epsilon"], "mu_settled_after_s": dipped["duration_s"]}  # and not back by the end
    changed = [dict(r, **dip) if r is dipped else r for r in rows]
    text = report.markdown(changed)
    table = baseline_table(text)
    assert table == expected(changed) and table["standard_qp"][3] == str(int(expected(rows)["standard_qp"][3]) + 1)
    listed = text.split("## Where another controller survives and proposed does not")[1].split("## Worst runs")[0]
    assert f"`{dipped['key']}` proposed: failed mu_ok; min μ/ε 0.5" in listed
    assert spec_of(dipped).command() in listed


def test_worst_run_command_reproduces_its_row(sweep8, tmp_path: Path) -> None:
    out, _, _ = sweep8
    commands = [line.strip().strip("`") for line in (out / "report.md").read_text().splitlines()
                if line.strip().startswith("`passivity-cbf run ")]  # fmt: skip
    assert commands, "the report lists worst runs with their commands"
    argv = commands[0].split()[1:]
    summary = tmp_path / "s.json"
    result = cli(*argv, "--quiet", "--summary", str(summary))
    assert result.returncode == 0, result.stderr
    s = json.loads(summary.read_text())
    row = next(r for r in rows_of(out) if r["key"] == s["run_key"])
    for name in ("steps", "steps_vdot_positive", "steps_mu_below_eps", "qp_failures", "diverged", "joint_limit_steps"):
        assert s[name] == row[name], name
    for name in ("min_mu", "max_vdot", "v_end", "max_abs_tau", "final_goal_position_error_m"):
        assert s[name] == pytest.approx(row[name], rel=1e-9, abs=1e-15), name


def test_resume_after_sigkill_and_stop_on_ctrl_c(tmp_path: Path) -> None:
    out = tmp_path / "study"
    args = ["sweep", "--out", str(out), "--goals", "random:3", "--controllers", "proposed", "unconstrained",
            "--workers", "1", "--duration", "0.5"]  # fmt: skip
    keys = keys_of(*args[1:])

    def start_and_wait_for(n_rows: int) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            path = out / "runs.jsonl"
            if path.exists() and path.read_text().count("\n") >= n_rows:
                return proc
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        raise AssertionError("the sweep wrote no rows")

    proc = start_and_wait_for(1)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, as a dead node would
    proc.communicate()
    n_killed = len(rows_of(out))
    assert 1 <= n_killed < len(keys)
    with open(out / "runs.jsonl", "a") as f:  # and a line torn by the kill
        f.write('{"key": "torn')

    proc = start_and_wait_for(n_killed + 1)
    workers = children(proc.pid)
    proc.send_signal(signal.SIGINT)  # Ctrl-C: stop, keep what finished, still write the outputs
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert workers and all_gone(workers)  # they stopped with it
    assert "stopping" in stderr and (out / "report.md").exists() and (out / "runs.parquet").exists()
    n_stopped = len(rows_of(out))
    assert n_killed < n_stopped

    result = cli(*args)
    assert result.returncode == 0, result.stderr
    assert f"{n_stopped} already in" in result.stderr
    rows = rows_of(out)
    assert sorted(r["key"] for r in rows) == sorted(keys)  # every key exactly once
    assert pq.read_table(out / "runs.parquet").num_rows == len(keys)


def children(pid: int) -> list[int]:
    """The processes `pid` started (Linux: /proc/PID/task/*/children)."""
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir() for c in (task / "children").read_text().split()]


def all_gone(pids: list[int], within_s: float = 10.0) -> bool:
    """Whether every process in `pids` has exited (a zombie that init has yet to reap counts as gone) within
    `within_s` (multiprocessing's resource tracker leaves once its pipe closes)."""
    def alive(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except (FileNotFoundError, ProcessLookupError):
            return False

    deadline = time.monotonic() + within_s
    while any(alive(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def test_sigterm_stops_the_sweep_and_its_workers(tmp_path: Path) -> None:
    """SIGTERM (a job scheduler, `kill`) stops a sweep as Ctrl-C does: its workers end with it (they were left
    running, orphaned, before), the finished runs are kept and the exit code says which signal (143)."""
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "sweep", "--out", str(out), "--goals", "random:6",
                             "--controllers", "proposed", "--duration", "1", "--workers", "2", "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not ((out / "runs.jsonl").exists() and (out / "runs.jsonl").read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    workers = children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert len(workers) >= 2 and all_gone(workers)
    assert len(rows_of(out)) >= 1 and (out / "report.md").exists()


def test_worker_that_dies_is_retried_once_then_recorded_and_retry_errors_reruns_it(tmp_path: Path) -> None:
    out = tmp_path / "study"
    args = ["sweep", "--out", str(out), "--goals", "random:2", "--controllers", "proposed", "unconstrained",
            "--duration", "0.2", "--workers", "1", "--quiet"]  # fmt: skip
    keys = keys_of(*args[1:])
    doomed = keys[1]
    result = cli(*args, env={**os.environ, CRASH_ENV: doomed})  # that run's worker os._exit()s, every time
    assert result.returncode == 0, result.stderr
    by_key = {r["key"]: r for r in rows_of(out)}
    assert set(by_key) == set(keys) and len(rows_of(out)) == len(keys)
    assert by_key[doomed]["status"] == "error" and by_key[doomed]["attempts"] == 2 and "died" in by_key[doomed]["error"]
    assert all(r["status"] == "ok" and r["steps"] == 200 and r["attempts"] == 1 for k, r in by_key.items() if k != doomed)
    assert spec_of(by_key[doomed]).key() == doomed  # an error row still says what was run
    assert "## Errors (1)" in (out / "report.md").read_text()

    result = cli(*args, "--retry-errors")  # the cause is gone: the run now succeeds and replaces its error row
    assert result.returncode == 0, result.stderr
    rows = rows_of(out)
    assert sorted(r["key"] for r in rows) == sorted(keys) and all(r["status"] == "ok" for r in rows)
    assert "retrying 1 runs" in result.stderr


def test_a_run_that_raises_is_an_error_row_and_is_not_retried() -> None:
    spec = RunSpec(scenario="reachable", duration=0.01)
    object.__setattr__(spec, "scenario", "no-such-scenario")  # a spec that got past validation: execute raises
    rows: list[dict] = []
    pool = LocalPool(1, ["proposed"])
    try:
        assert pool.run([Task(spec, {"goal": 0})], rows.append) is True
    finally:
        pool.close()
    assert len(rows) == 1 and rows[0]["status"] == "error" and rows[0]["attempts"] == 1
    assert "no-such-scenario" in rows[0]["error"]


@pytest.mark.parametrize(
    "args, option",
    [
        (["--goals", "random:0"], "--goals"),
        (["--goals", "random:x"], "--goals"),
        (["--goals", "/nonexistent.csv"], "--goals"),
        (["--shell", "1.0", "0.5"], "--shell"),
        (["--epsilon", "0.03", "0"], "--epsilon"),
        (["--control-rate", "1e7"], "--control-rate"),
        (["--push", "-5"], "--push"),
        (["--joint-friction", "-1"], "--joint-friction"),
        (["--joint-damping", "nan"], "--joint-damping"),
        (["--workers", "0"], "--workers"),
        (["--duration", "0"], "--duration"),
        (["--sim-dt", "-1"], "--sim-dt"),
        (["--integrator", "rk2"], "--integrator"),
        (["--controllers", "pid"], "--controllers"),
    ],
)
def test_bad_sweep_input_exits_2_with_one_line(args: list[str], option: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:  # fmt: skip
    assert main(["sweep", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_random_goals_fill_the_shell_reproducibly() -> None:
    goals = random_goals(500, 0.3, 1.6, seed=1)
    p = np.array([g.position for g in goals])
    r = np.linalg.norm(p - SHELL_CENTRE, axis=1)
    assert r.min() >= 0.3 and r.max() <= 1.6 and p[:, 2].min() >= MIN_GOAL_Z
    assert np.median(r) > 1.0  # uniform in volume: most of the shell's volume is far out
    assert all(g.rpy[:2] == (math.pi, 0.0) for g in goals) and np.ptp([g.rpy[2] for g in goals]) > 6
    assert random_goals(5, 0.3, 1.6, seed=1) == goals[:5] and random_goals(5, 0.3, 1.6, seed=2) != goals[:5]


def test_grid_and_file_goals(tmp_path: Path) -> None:
    grid = grid_goals(5, 0.3, 1.6)
    r = np.linalg.norm(np.array([g.position for g in grid]) - SHELL_CENTRE, axis=1)
    assert 0 < len(grid) < 125 and r.min() >= 0.3 and r.max() <= 1.6
    path = tmp_path / "g.csv"
    path.write_text("# x y z r p y\n0.3 0.4 0.35 3.1 0 1.5\n0.1,0.2,0.9,0,0,0\n")
    assert [g.position for g in file_goals(path)] == [(0.3, 0.4, 0.35), (0.1, 0.2, 0.9)]
    path.write_text("0.3 0.4 0.35 3.1 0\n")
    with pytest.raises(GoalsError, match=":1:"):
        file_goals(path)


def test_a_sweep_over_two_robots_gives_both_the_same_goals_and_disturbances() -> None:
    """`--robot gen3 panda`: each goal and push for both arms alike (the direction does not depend on the robot),
    each task's spec and axes naming its robot; a robot's own motor limits on another robot are refused."""
    args = ["sweep", "--out", "x", "--goals", "random:3", "--controllers", "proposed", "--push", "30", "--seed", "4",
            "--robot", "gen3", "panda", "--duration", "1"]  # fmt: skip
    tasks = tasks_from_args(build_parser().parse_args(args))
    assert len(tasks) == 6 and [t.axes["robot"] for t in tasks[:2]] == ["gen3", "panda"]
    for gen3, panda in zip(tasks[::2], tasks[1::2]):
        assert gen3.spec.robot == "gen3" and panda.spec.robot == "panda"
        assert gen3.spec.pushes == panda.spec.pushes and gen3.spec.goal_position == panda.spec.goal_position
    assert tasks_from_args(build_parser().parse_args(["sweep", "--out", "x", "--robot", "panda", "--torque-limits",
                                                      "panda", "--goals", "random:1"]))[0].spec.torque_limits == "panda"
    result = cli("sweep", "--out", "x", "--robot", "gen3", "panda", "--torque-limits", "panda", "--goals", "random:1")
    assert result.returncode == 2 and "--torque-limits" in result.stderr and "motors" in result.stderr


def test_joint_damping_and_friction_are_axes_that_leave_the_other_cells_disturbances_as_they_were() -> None:
    """`--joint-damping` and `--joint-friction` set the plant of their runs; at 0 the push and drag directions are
    those of a sweep without the axes (published sweeps reproduce), at other values fresh ones."""
    base = ["sweep", "--out", "x", "--goals", "random:2", "--controllers", "proposed", "--push", "30", "--drag", "150",
            "--seed", "5", "--duration", "1"]  # fmt: skip
    plain = tasks_from_args(build_parser().parse_args(base))
    tasks = tasks_from_args(build_parser().parse_args([*base, "--joint-damping", "0", "2", "--joint-friction", "0", "1"]))
    assert len(tasks) == 4 * len(plain)
    plants = {(t.spec.joint_damping, t.spec.joint_friction) for t in tasks}
    assert plants == {(0.0, 0.0), (0.0, 1.0), (2.0, 0.0), (2.0, 1.0)}
    at_zero = [t for t in tasks if t.spec.joint_damping == 0 and t.spec.joint_friction == 0]
    assert [t.key for t in at_zero] == [t.key for t in plain]
    damped = [t for t in tasks if t.spec.joint_damping == 2 and t.spec.joint_friction == 0]
    assert all(d.spec.pushes[0].force != p.spec.pushes[0].force for d, p in zip(damped, plain))
    assert damped[0].spec.argv()[-2:] == ["--joint-damping", "2.0"] and damped[0].axes["joint_damping"] == 2.0
