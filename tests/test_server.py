"""The web app's session and UI logic against a real in-process viser server (no browser).

GUI callbacks are driven by assigning `handle.value`, which makes viser fire them as a client would.
Every test starts its own `App` on free ports and stops it.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk
from tests.webapp_helpers import free_port, rrd_contents, rrd_times, start_app, wait_until

from app.web.live_telemetry import port_in_use
from app.web.robot_view import matrix_from_quat, singularity_tint
from app.web.ui import MAX_GOAL_DISTANCE_M, MAX_PUSH_N, clamp_goal
from tests.gen3 import SCENARIOS

PLOTS = ("/plots/V", "/plots/Vdot", "/plots/mu", "/plots/epsilon")


@pytest.fixture
def app(tmp_path: Path):
    app = start_app(tmp_path / "recordings")
    wait_until(lambda: app.loop.latest is not None, what="the first tick")
    yield app
    app.stop()


def notices(app) -> list[str]:
    return [n.text for n in app.loop.notices]


def latest_tick_after(app, t: float):
    """The first published tick later than simulated time t."""
    return wait_until(lambda: (tick := app.loop.latest) is not None and tick.t > t and tick, what=f"a tick after {t}")


def test_loop_runs_in_real_time_and_the_status_shows_it(app) -> None:
    time.sleep(1.2)
    stats = app.loop.stats()
    assert stats.rate_hz > 200 and 0.2 < stats.realtime_factor <= 1.05
    assert math.isfinite(stats.step_p99_us) and stats.step_p99_us >= stats.step_median_us
    app.panel.refresh_status(app.loop.latest)
    status = app.panel.status.content
    for word in ("proposed", "μ", "ε", "V̇", "CBF", "passivity", "QP", "p99", "real-time factor"):
        assert word in status


def test_controller_switch_takes_effect_without_reset(app) -> None:
    before = app.loop.latest
    app.panel.controller.value = "damped_ls"
    tick = wait_until(lambda: (t := app.loop.latest).command.controller == "damped_ls" and t, what="the switch")
    assert tick.t > before.t  # simulated time ran on: no reset
    assert app.loop.stats().resets == 0
    assert "controller → damped_ls" in notices(app)


def test_unknown_controller_is_reverted_with_a_notice(app) -> None:
    app.panel.controller.value = "bogus"
    assert app.panel.controller.value == "proposed"
    assert any("'bogus' is not an option" in n for n in notices(app))
    assert latest_tick_after(app, app.loop.latest.t).command.controller == "proposed"


def test_sliders_set_params_and_out_of_range_values_are_clamped(app) -> None:
    app.panel.sliders["epsilon"].value = 0.05
    assert app.loop.params.epsilon == 0.05
    wait_until(lambda: app.loop.session.params.epsilon == 0.05, what="ε to reach the session")

    app.panel.sliders["epsilon"].value = 0.5
    assert app.panel.sliders["epsilon"].value == 0.06 and app.loop.params.epsilon == 0.06
    assert any("epsilon: 0.5 is outside [0.005, 0.06]" in n for n in notices(app))

    app.panel.sliders["w1"].value = float("nan")  # not finite: back to the current value
    assert app.loop.params.w1 == 1.0 and app.panel.sliders["w1"].value == 0.0

    app.panel.sliders["w2"].value = 2.0  # log₁₀ slider
    assert app.loop.params.w2 == pytest.approx(100.0)
    app.panel.push_force.value = -5.0
    assert app.panel.push_force.value == 0.0


def test_goal_preset_moves_gizmo_and_goal(app) -> None:
    app.panel.preset.value = "reachable"
    target = SCENARIOS["reachable"].goal_position
    np.testing.assert_allclose(app.panel.gizmo.position, target)
    wait_until(lambda: np.allclose(app.loop.latest.goal.p, target), what="the goal to reach the session")


def test_goal_to_tool_puts_goal_and_gizmo_at_the_tool(app) -> None:
    app.panel.preset.value = "reachable"  # a goal away from the tool
    tick = latest_tick_after(app, 0.2)
    app.panel.goal_to_tool_button.value = True
    goal = app.loop.goal
    assert np.linalg.norm(goal.p - tick.tool_p) < 0.05  # where the tool was a moment ago
    np.testing.assert_allclose(app.panel.gizmo.position, goal.p)
    np.testing.assert_allclose(matrix_from_quat(np.array(app.panel.gizmo.wxyz)), goal.R, atol=1e-9)
    later = wait_until(lambda: (t := app.loop.latest).goal is goal and t, what="the goal to reach the session")
    np.testing.assert_allclose(later.goal.p, goal.p)
    assert "goal → the tool's pose" in notices(app)


def test_identical_consecutive_notices_collapse_with_a_count(app) -> None:
    for _ in range(12):
        app.panel.sliders["epsilon"].value = 0.5  # clamped to 0.06 each time, with the same notice
    app.panel.controller.value = "damped_ls"
    app.panel.sliders["epsilon"].value = 0.5
    lines = [n.line() for n in app.loop.notices]
    clamped = "⚠ epsilon: 0.5 is outside [0.005, 0.06]; set to 0.06"
    assert lines[-3:] == [f"{clamped} (×12)", "controller → damped_ls", clamped]
    app.panel.refresh_status(app.loop.latest)
    assert f"{clamped} (×12)" in app.panel.notices.content


def test_far_or_non_finite_goals_are_clamped_or_rejected() -> None:
    goal, notice = clamp_goal(np.array([3.0, 4.0, 0.0]), np.array([1.0, 0, 0, 0]))
    assert np.linalg.norm(goal.p) == pytest.approx(MAX_GOAL_DISTANCE_M) and "clamped" in notice
    goal, notice = clamp_goal(np.array([0.3, 0.2, 0.4]), np.array([0.0, 0, 0, 2.0]))
    assert notice is None
    np.testing.assert_allclose(goal.R, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    for position, wxyz in (([np.nan, 0, 0], [1, 0, 0, 0]), ([0.3, 0, 0], [0, 0, 0, 0]), ([0, 0, 0], [np.inf, 0, 0, 0])):
        assert clamp_goal(np.array(position), np.array(wxyz)) == (None, "goal rejected: its pose is not finite")


def test_gizmo_drag_far_away_is_clamped_and_a_bad_pose_rejected(app) -> None:
    app.panel.gizmo.position = (0.0, 10.0, 0.0)  # as a client's drag leaves it, then its callback
    app.panel.on_gizmo_moved()
    np.testing.assert_allclose(app.panel.gizmo.position, (0.0, MAX_GOAL_DISTANCE_M, 0.0))
    np.testing.assert_allclose(app.loop.goal.p, (0.0, MAX_GOAL_DISTANCE_M, 0.0))
    assert any("clamped to 2 m" in n for n in notices(app))

    app.panel.gizmo.position = (np.nan, 0.0, 0.0)
    app.panel.on_gizmo_moved()
    np.testing.assert_allclose(app.loop.goal.p, (0.0, MAX_GOAL_DISTANCE_M, 0.0))  # the last valid goal kept
    np.testing.assert_allclose(app.panel.gizmo.position, (0.0, MAX_GOAL_DISTANCE_M, 0.0))
    assert "goal rejected: its pose is not finite" in notices(app)
    assert latest_tick_after(app, app.loop.latest.t).diverged is False


def test_divergence_resets_the_arm_with_a_notice(app) -> None:
    app.panel.controller.value = "unconstrained"  # blows up at the paper's singularity after ~0.6 s
    wait_until(lambda: app.loop.stats().resets >= 1, timeout=20, what="a divergence reset")
    assert any("unconstrained diverged" in n and "reset to q₀" in n for n in notices(app))
    assert app.loop.running
    tick = latest_tick_after(app, 0.05)
    assert np.all(np.isfinite(tick.q))
    app.panel.refresh_status(tick)
    resets = int(re.search(r"divergence resets (\d+)", app.panel.status.content).group(1))
    assert resets >= 1


def test_qp_failure_shows_in_status_and_the_loop_continues(app) -> None:
    good = app.loop.session.params
    app.panel.controller.value = "standard_qp"
    # Weights that overflow the QP's data to inf (a non-finite goal no longer gets this far: `Goal` refuses it):
    # the QP refuses its input and the fallback torque runs.
    app.loop.session.request(params=good.with_(w1=1e308, w2=1e308))
    wait_until(lambda: app.loop.stats().fallbacks > 0, what="a QP failure")
    app.loop.session.request(params=good)
    ticks = app.loop.stats().ticks
    wait_until(lambda: app.loop.stats().ticks > ticks + 100, what="the loop to continue")
    tick = latest_tick_after(app, 0.05)
    assert not tick.command.fallback and tick.command.qp_status == "solved"
    app.panel.refresh_status(tick)
    assert f"fallbacks {app.loop.stats().fallbacks}" in app.panel.status.content


def test_pause_resume_reset_and_push(app) -> None:
    wait_until(lambda: app.loop.latest.t > 0.02, what="some ticks")  # so that the reset's tick (t = 0) is new
    app.panel.pause_button.value = True
    assert app.panel.resume_button.disabled is False and app.panel.pause_button.disabled is True
    time.sleep(0.1)
    ticks = app.loop.stats().ticks
    time.sleep(0.3)
    assert app.loop.stats().ticks == ticks and app.loop.stats().paused
    app.panel.reset_button.value = True  # while paused: one tick shows the arm at q₀
    wait_until(lambda: app.loop.latest.t == 0.0, what="the reset while paused")
    time.sleep(0.1)
    assert app.loop.stats().ticks == ticks + 1  # exactly one
    np.testing.assert_allclose(app.loop.latest.q, SCENARIOS["paper"].q0)
    app.panel.resume_button.value = True
    wait_until(lambda: app.loop.stats().ticks > ticks + 50, what="ticks after resume")

    wait_until(lambda: app.loop.latest.t > 0.3, what="some simulated time")
    app.panel.reset_button.value = True
    wait_until(lambda: app.loop.latest.t < 0.1, what="the reset")
    np.testing.assert_allclose(app.loop.latest.goal.p, SCENARIOS["paper"].goal_position)  # goal kept

    app.panel.push_direction.value = "+z"
    app.panel.push_button.value = True
    assert any(n.startswith("push [0.0, 0.0, 30.0] N") for n in notices(app))
    app.panel.push_direction.value = "sideways"
    assert app.panel.push_direction.value == "random"


def test_recording_keeps_every_tick_and_marks_switches(app, tmp_path: Path) -> None:
    before = app.loop.clock
    app.panel.start_button.value = True
    assert app.telemetry.recording and app.panel.stop_button.disabled is False
    app.panel.controller.value = "damped_ls"
    time.sleep(0.6)
    before_stop = app.loop.clock
    app.panel.stop_button.value = True  # no client (a closed tab): saved, not downloaded
    assert not app.telemetry.recording and app.panel.start_button.disabled is False
    files = list((tmp_path / "recordings").glob("passivity-cbf-*.rrd"))
    assert len(files) == 1
    rows, events = rrd_contents(files[0])
    for path in PLOTS:  # every tick between start and stop, not decimated, none missing or repeated
        t = rrd_times(files[0], path)
        assert rows[path] == len(t) and before - 1e-9 <= t[0] < before + 0.2 and t[-1] >= before_stop - 2e-3
        np.testing.assert_allclose(np.diff(t), app.loop.session.dt, atol=2e-9)
    assert "controller → damped_ls" in events and "recording started" in events
    assert rerun.chunk.RrdReader(str(files[0])).blueprints()  # opens with the three-view layout
    verify = subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", "verify", str(files[0])], capture_output=True)
    assert verify.returncode == 0, verify.stderr


def test_shutdown_saves_an_open_recording(tmp_path: Path) -> None:
    app = start_app(tmp_path / "recs")
    app.panel.start_button.value = True
    time.sleep(0.3)
    started = time.perf_counter()
    app.stop()
    assert time.perf_counter() - started < 2.0
    (path,) = (tmp_path / "recs").glob("*.rrd")
    rows, _ = rrd_contents(path)
    assert all(rows[p] > 50 for p in PLOTS)
    assert not port_in_use("127.0.0.1", app.server.get_port())


def test_live_stream_reaches_a_rerun_viewer(tmp_path: Path) -> None:
    """A headless Rerun viewer connected to the live proxy receives the plots and the switch event, then compare
    mode's four arms under compare/<controller>/."""
    app = start_app(tmp_path / "recs", rerun=True)
    received = tmp_path / "live.rrd"
    viewer = subprocess.Popen([sys.executable, "-m", "rerun_cli", "--headless", "--port", str(free_port()),
                               "--save", str(received), app.rerun.grpc_url],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        time.sleep(1.5)
        app.panel.controller.value = "damped_ls"
        time.sleep(1.5)
        app.panel.compare.value = True
        wait_until(lambda: app.loop.compare, what="compare mode")
        time.sleep(2.0)
    finally:
        app.stop()
        viewer.send_signal(signal.SIGINT)
        viewer.wait(10)
    rows, events = rrd_contents(received)
    assert all(rows.get(p, 0) > 100 for p in PLOTS), rows
    assert "controller → damped_ls" in events and "compare mode: the four controllers from q₀" in events
    for name in ("unconstrained", "damped_ls", "standard_qp", "proposed"):
        assert rows.get(f"/compare/{name}/plots/mu", 0) > 20, (name, rows)
    for port in (app.rerun.grpc_port, app.rerun.web_port):
        assert not port_in_use("127.0.0.1", port)


def test_stop_survives_a_dead_rerun_proxy(tmp_path: Path, capsys) -> None:
    app = start_app(tmp_path / "recs", rerun=True)
    time.sleep(1.0)
    app.rerun._proc.kill()  # the proxy dies under the app (seen once in a fresh clone, cause unknown)
    app.rerun._proc.wait()
    time.sleep(0.5)
    app.stop()  # no exception: every part still stops
    assert not port_in_use("127.0.0.1", app.server.get_port())
    assert not app.loop.running


def serve_process(recordings: Path) -> tuple[subprocess.Popen, list[int]]:
    """`passivity-cbf serve` in a process of its own on three free ports (viser, Rerun gRPC, Rerun web)."""
    ports = [free_port() for _ in range(3)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(ports[0]), "--rerun-grpc-port", str(ports[1]),
         "--rerun-web-port", str(ports[2]), "--recordings-dir", str(recordings)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    return proc, ports


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_serve_stops_on_a_signal_within_two_seconds(tmp_path: Path, sig: signal.Signals) -> None:
    proc, ports = serve_process(tmp_path)
    try:
        line = ""
        while "page at" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        url = line.split("page at ")[1].strip()
        assert url.startswith("http://127.0.0.1:")
        assert "live plots at http://127.0.0.1:" in proc.stdout.readline()
        assert all(port_in_use("127.0.0.1", p) for p in ports)
        time.sleep(1.0)
        started = time.perf_counter()
        proc.send_signal(sig)
        code = proc.wait(5)
        elapsed = time.perf_counter() - started
        log = proc.stderr.read()  # its own account of the stop ("stopped in … s"), for a failure's message
        assert code == 0, log
        assert elapsed < 2.0, (elapsed, log)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not any(port_in_use("127.0.0.1", p) for p in ports)


def test_a_killed_server_takes_its_rerun_subprocess_with_it(tmp_path: Path) -> None:
    """SIGKILL gives the server no chance to stop its Rerun subprocess: the kernel does (PR_SET_PDEATHSIG), so its
    ports are free for the next `serve`."""
    proc, ports = serve_process(tmp_path)
    try:
        while "live plots at" not in (line := proc.stdout.readline()):
            assert line or proc.poll() is None, "serve exited before serving"
        assert port_in_use("127.0.0.1", ports[1]) and port_in_use("127.0.0.1", ports[2])
    finally:
        proc.kill()
        proc.wait(5)
    wait_until(lambda: not port_in_use("127.0.0.1", ports[1]) and not port_in_use("127.0.0.1", ports[2]), timeout=10,
               what="the orphaned rerun subprocess to go")  # fmt: skip


def test_serve_refuses_a_busy_rerun_port(tmp_path: Path) -> None:
    app = start_app(tmp_path, rerun=True)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(free_port()),
             "--rerun-grpc-port", str(app.rerun.grpc_port), "--rerun-web-port", str(free_port())],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    finally:
        app.stop()
    assert proc.returncode == 1
    assert f"port {app.rerun.grpc_port} on 127.0.0.1 is already in use" in proc.stderr


@pytest.mark.parametrize("argv, message", [
    (["--port", "70000"], "argument --port: not a port: 70000"),
    (["--port", "9090"], "must differ"),
    (["--control-rate", "-5"], "argument --control-rate: must be positive"),
    (["--rerun-memory", "0MB"], "argument --rerun-memory: must be positive"),
    (["--rerun-memory", "lots"], "argument --rerun-memory: not a memory size"),
])  # fmt: skip
def test_serve_rejects_bad_options_with_one_line(argv: list[str], message: str, capsys) -> None:
    from app.cli import main

    assert main(["serve", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_scene_poses_the_arm_like_mujoco_and_tints_it_near_the_singularity(app) -> None:
    panel = app.panel
    app.panel.pause_button.value = True
    time.sleep(0.1)  # the render thread is done with the last tick
    tick = app.loop.latest
    panel.render(tick)
    view = panel.robot
    # MuJoCo's kinematics in the view put the tool site where pinocchio's model (the controller's) has it.
    frame = view._frames[view.tool_body]
    site = np.array(frame.position) + matrix_from_quat(np.array(frame.wxyz)) @ view._site_pos
    np.testing.assert_allclose(site, tick.tool_p, atol=1e-9)
    np.testing.assert_allclose(panel.tool.position, tick.tool_p)
    np.testing.assert_allclose(view.ghost.position, tick.reference.p)
    assert len(view._frames) == 8 and len(view._meshes) == 9  # Kinova's 8 link meshes and the gripper block
    model = app.loop.session.sim.model
    assert sum(len(handle.faces) for handle, _ in view._meshes) == model.mesh_facenum.sum() + 12  # a box: 12
    assert singularity_tint(0.5, 0.03) == 0.0 and singularity_tint(0.03, 0.03) == 1.0
    assert singularity_tint(0.045, 0.03) == pytest.approx(0.5) and singularity_tint(float("nan"), 0.03) == 1.0
    view.set_tint(0.0)
    assert view.set_tint(1.0) and not view.set_tint(1.0)  # colours resent only on a visible change
    assert all(handle.color[0] > 200 and handle.color[1] < 40 for handle, _ in view._meshes)


def test_the_robot_chooser_switches_every_arm_at_the_next_reset(app) -> None:
    """Chosen on the page, the Panda takes over at the next Reset only: its session, its view, its goal, its
    payload limit and its motors; an unknown robot is refused with a notice and the dropdown snaps back."""
    panel = app.panel
    assert not app.loop.set_robot("nosuch") and "robot refused" in notices(app)[-1]
    panel.robot_choice.value = "panda"
    panel._on_robot()
    time.sleep(0.2)
    assert app.loop.robot == "gen3" and notices(app)[-1] == "robot → panda at the next Reset"
    app.loop.reset()
    wait_until(lambda: app.loop.robot == "panda" and "Franka Panda" in panel.header.content, what="the switch")
    panda = app.loop.session
    assert panda.description.joint_names[0] == "joint1" and panda.sim.model.nu == 7
    goal = panda.scenario.goal_position  # the same preset (paper), the Panda's goal
    np.testing.assert_allclose(app.loop.goal.p, goal)
    np.testing.assert_allclose(panel.gizmo.position, goal)
    assert panel.robot is panel._views["panda"] and not panel._views["gen3"].ghost.visible
    assert panel.interaction.payload.max == panda.description.max_payload_kg == 3.0
    assert "(87, 87, 87, 87, 12, 12, 12 N·m" in panel.interaction.limits.hint
    assert "Franka Panda's largest μ is ≈ 0.13" in panel.sliders["epsilon"].hint
    panel.interaction.limits.value = True
    panel.interaction._on_plant()
    assert app.loop.plant.torque_limits == "panda"
    wait_until(lambda: app.loop.latest is not None and app.loop.latest.t > 0.5, what="the Panda to run")
    assert app.loop.latest.q.shape == (7,) and app.loop.latest.command.controller == "proposed"


def test_the_push_slider_stops_where_the_arms_motors_were_shown_to_hold(app) -> None:
    """With the Gen3's motor limits applied (at the next reset) the `Push force (N)` slider ends at the Gen3's
    `max_push_within_motors_n` and a push is capped there; without them, and on the Panda, whose motors hold the
    page's 60 N, it ends at 60 N again."""
    panel = app.panel
    gen3 = app.loop.session.description
    cap = gen3.max_push_within_motors_n
    assert 0 < cap < MAX_PUSH_N and panel.push_force.max == MAX_PUSH_N
    panel.push_force.value = MAX_PUSH_N
    panel.interaction.limits.value = True  # asked for: the running plant keeps its unlimited motors until the reset
    panel.refresh_status(app.loop.latest)
    assert panel.push_force.max == MAX_PUSH_N and panel.push_force.value == MAX_PUSH_N
    app.loop.reset()
    wait_until(lambda: app.loop.session.sim.plant.torque_limits is not None, what="the limits at the reset")
    panel.refresh_status(app.loop.latest)
    assert panel.push_force.max == cap and panel.push_force.value == cap
    assert f"at most {cap:g} N while the Kinova Gen3's motor torque limits are on" in panel.push_force.hint
    panel.push_force.value = MAX_PUSH_N  # a client past the end: clamped with a notice
    assert panel.push_force.value == cap and f"outside [0, {cap:g}]" in notices(app)[-1]
    panel.push_direction.value = "+z"
    panel.push_button.value = True
    assert notices(app)[-1].startswith(f"push [0.0, 0.0, {cap:.1f}] N")
    panel.robot_choice.value = "panda"
    wait_until(lambda: app.loop.next_robot == "panda", what="the Panda chosen")
    app.loop.reset()
    wait_until(lambda: app.loop.robot == "panda" and app.loop.session.sim.plant.torque_limits is not None,
               what="the Panda with its motor limits")  # fmt: skip
    panel.refresh_status(app.loop.latest)
    assert panel.push_force.max == MAX_PUSH_N and "at most 60 N" in panel.push_force.hint


def test_the_plant_and_epsilon_hints_carry_the_arms_own_figures(app) -> None:
    """The hints are written from the robot's description and MJCF, not from one arm's figures in the code."""
    panel, session = app.panel, app.loop.session
    limits = ", ".join(f"{x:g}" for x in session.sim.plant_config.torque_limits)
    assert f"({limits} N·m, its MJCF)" in panel.interaction.limits.hint and "39, 39, 39, 39, 9, 9, 9" in limits
    assert "4 kg" in panel.interaction.payload.hint and "Kinova Gen3" in panel.interaction.payload.hint
    assert "largest μ is ≈ 0.11" in panel.sliders["epsilon"].hint and "q₀'s μ is 0.039" in panel.sliders["epsilon"].hint
