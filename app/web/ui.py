"""The viser page: the arm, the goal gizmo, the reference ghost, the controls and the status panel.

Every GUI handle is created on the server (not per client), so all tabs share one state: a change in
one tab shows in all. viser does not validate input, so every callback does: out-of-range slider values
and unknown dropdown options are clamped or reverted with a visible notice, and a goal too far from the
base or non-finite is clamped or rejected. Callbacks run on viser's thread pool; they only talk to the
control loop through `LiveLoop`'s thread-safe methods. A render thread (not the control thread) poses
the arm at `RENDER_HZ` and refreshes the status and the in-page plot a few times a second. In compare mode
(`compare_ui.py`) it draws the four arms and the status table instead; it follows the mode the control loop
runs, whoever switched it (the toggle in any tab, `serve --compare`).
"""

from __future__ import annotations

import collections
import math
import mmap
import threading
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import viser
import viser.uplot as uplot

from controllers import CONTROLLER_NAMES, Goal, ParamError

from ..world.robots import get_scenario, load_robot, robot_names
from ..world.session import Session, Tick
from .compare_ui import OFFSETS, CompareView, compare_status_markdown
from .interaction_ui import InteractionPanel
from .live_loop import LiveLoop, LoopStats, Notice
from .live_telemetry import LiveTelemetry
from .robot_view import RobotView, matrix_from_quat, quat_from_matrix, singularity_tint

RENDER_HZ = 30.0
STATUS_EVERY = 8  # render frames per status refresh (≈ 4 Hz)
COMPARE_FRAME_EVERY = 6  # compare mode poses its four arms every sixth frame (5 Hz): four times the scene updates
PLOT_WINDOW_S = 10.0  # in-page plot: the last seconds of μ, V and V̇
CAMERA_POSITION, CAMERA_LOOK_AT = (0.75, -1.35, 1.0), (0.15, 0.6, 0.35)  # the initial view (m)
MAX_GOAL_DISTANCE_M = 2.0  # goals farther than this from the base are clamped onto this sphere
PRESETS = {"paper (unreachable)": "paper", "reachable": "reachable", "overhead (singular)": "overhead"}
PUSH_DIRECTIONS = {"random": None, "+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
                   "+z": (0, 0, 1), "-z": (0, 0, -1)}  # fmt: skip
PUSH_DURATION_S = 0.2
NOTICE_CHARS = 48  # the status shows the latest notice on one line; the Notices folder has them in full

# The largest 0.2 s push of the robustness study: 200 of 200 random goals kept every guarantee under 60 N pushes in
# random directions (docs/guarantees.md, "Pushes, drags and payloads"). With the motors' torque limits on, the arm's
# own figure (robot.toml's `max_push_within_motors_n`) caps it further.
MAX_PUSH_N = 60.0

@dataclass(frozen=True, slots=True)
class SliderSpec:
    """A parameter slider. With `log`, the slider shows log₁₀ of the parameter."""

    label: str
    field: str
    low: float
    high: float
    step: float
    log: bool = False
    hint: str = ""

    def to_param(self, shown: float) -> float:
        return 10.0**shown if self.log else shown

    def to_shown(self, value: float) -> float:
        return round(math.log10(value), 6) if self.log else value


SLIDERS = (
    SliderSpec("epsilon", "epsilon", 0.005, 0.06, 0.001,
               hint="manipulability bound: the CBF keeps μ ≥ ε (the arm's figures: `epsilon_hint`)"),
    SliderSpec("w1 (log₁₀)", "w1", -2.0, 0.0, 0.1, log=True,
               hint="weight of ‖u_r − u_nom‖² (proposed); at most 1, so that with w2 ≥ 10 the reference stays cheaper "
                    "than the arm: where it was dearer the V̇ row was met with the arm's acceleration, alternating from "
                    "tick to tick (±5000 rad/s² on the wrist at w1/w2 = 10⁴), and the sampled loop created energy "
                    "(0.08 J at w1 = w2 = 1 with kp_ref 20, against ≤ 2 mJ at w2 ≥ 10; docs/guarantees.md, slider ranges). "
                    "At the cheap end a 150 N drag on 4 kg stays bounded (joints ≤ 17 rad/s) because the arm's task "
                    "acceleration keeps a floor in the cost (task_floor); without it runs diverged from w2/w1 = 100 up "
                    "(what still breaks, 6)"),  # fmt: skip
    SliderSpec("w2 (log₁₀)", "w2", 1.0, 3.0, 0.1, log=True,
               hint="weight of the arm's correction to eq. 9 (task residual and null-space motion); at least 10 (see w1)"),
    SliderSpec("kp_ref", "kp_ref", 0.5, 20.0, 0.5,
               hint="reference PD stiffness K_P^ref, 1/s²; the reference's speed stays within 1.5 m/s and 3 rad/s"),
    SliderSpec("kd_ref", "kd_ref", 0.5, 20.0, 0.5,
               hint="reference PD damping K_D^ref, 1/s; lightly damped settings oscillate, within the speed limits"),
)


def epsilon_hint(session: Session) -> str:
    """The ε slider's hint with the arm's own figures: its largest μ (robot.toml) and q₀'s."""
    robot = session.description
    mu0 = session.robot.terms(robot.q0, np.zeros(len(robot.q0))).mu
    return (f"manipulability bound: the CBF keeps μ ≥ ε (the {robot.title}'s largest μ is ≈ {robot.largest_mu:.2g}: "
            f"near it the safe set shrinks to a few postures; q₀'s μ is {mu0:.3f}, so above that the arm first climbs "
            "into the safe set)")


def push_limit(session: Session) -> tuple[float, str]:
    """The `Push force (N)` slider's end on the plant `session` runs, and its hint: `MAX_PUSH_N`, or less where the
    motors' torque limits are on and the arm's studies showed a smaller push safe within them."""
    robot = session.description
    hint = "the Push button's force on the tool"
    if session.sim.plant.torque_limits is None or robot.max_push_within_motors_n >= MAX_PUSH_N:
        return MAX_PUSH_N, f"{hint}; at most {MAX_PUSH_N:g} N, the largest push the robustness study holds"
    limit = robot.max_push_within_motors_n
    return limit, (f"{hint}; at most {limit:g} N while the {robot.title}'s motor torque limits are on: beyond, its "
                   "motors cannot absorb a push in every direction and some runs pass 20 rad/s (docs/guarantees.md, "
                   "the push the motors hold)")


def clamp_goal(position: np.ndarray, wxyz: np.ndarray,
               max_distance: float = MAX_GOAL_DISTANCE_M) -> tuple[Goal | None, str | None]:  # fmt: skip
    """A goal from a gizmo pose, and a notice when it was clamped; (None, notice) if it is unusable."""
    position, wxyz = np.asarray(position, dtype=float), np.asarray(wxyz, dtype=float)
    norm = float(np.linalg.norm(wxyz))
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(wxyz)) and norm > 1e-9):
        return None, "goal rejected: its pose is not finite"
    notice = None
    distance = float(np.linalg.norm(position))
    if distance > max_distance:
        position = position * (max_distance / distance)
        notice = f"goal {distance:.2f} m from the base: clamped to {max_distance:g} m"
    return Goal(R=matrix_from_quat(wxyz / norm), p=position), notice


def status_markdown(tick: Tick | None, stats: LoopStats, controller: str, epsilon: float, recording: bool,
                    notice: Notice | None = None, extra: tuple[str, ...] | list[str] = ()) -> str:  # fmt: skip
    """The status panel's text; a fixed number of lines once ticks run, so the controls below never move."""
    margin = tick.sampling_margin if tick is not None else math.inf
    sampling = (f"  ·  ⚠ **rate below the sampling bound** here (margin {margin:.2f}): unconstrained and damped_ls "
                "diverge, the QP controllers lower their damping") if margin < 1.0 else ""  # fmt: skip
    lines = [f"**Controller** `{controller}`{'  ·  **paused**' if stats.paused else ''}",
             f"**Loop** {stats.rate_hz:.0f} Hz, real-time factor {stats.realtime_factor:.2f}{sampling}",
             f"**Step** median {_us(stats.step_median_us)}, p99 {_us(stats.step_p99_us)}"]  # fmt: skip
    if tick is not None:
        c = tick.command
        below = "  **below ε**" if c.mu < epsilon else ""
        lines += [
            f"**μ** {c.mu:.4f} vs **ε** {epsilon:.3f}{below}",
            f"**V** {c.V:.4g} J, **V̇** {c.Vdot:.3g} W",
            f"**CBF** {'active' if c.cbf_active else 'inactive'}, "
            f"**passivity** {'active' if c.passivity_active else 'inactive'}",
            f"**QP** {c.qp_status}{' (fallback torque)' if c.fallback else ''}; fallbacks {stats.fallbacks}",
        ]  # fmt: skip
    lines += extra
    errors = f", **step errors {stats.errors}**" if stats.errors else ""
    lost = f", **telemetry dropped {stats.telemetry_dropped}**" if stats.telemetry_dropped else ""
    lines.append(f"ticks {stats.ticks}, dropped {stats.dropped_ticks}, divergence resets {stats.resets}{errors}{lost}"
                 f"{'  ·  **recording**' if recording else ''}")  # fmt: skip
    if notice is not None:
        text = notice.text if len(notice.text) <= NOTICE_CHARS else notice.text[: NOTICE_CHARS - 1] + "…"
        lines.append(replace(notice, text=text).line())
    return "  \n".join(lines)


SEND_MB_PER_S = 50.0  # assumed transfer rate to a tab (this machine or a LAN); a slower tab frees it later


def send_file(client: viser.ClientHandle, path: Path) -> None:
    """Send a file to one tab as a download, with a notification while it goes.

    The file is memory-mapped, not read (viser copies it into 1 MB messages). viser's per-tab sender keeps
    the last batch of messages it sent (up to 128 MB of the file, serialised) until it sends that tab
    another one, so the notification's final update, queued once the transfer should be over, is what
    lets that memory go."""
    size_mb = path.stat().st_size / 1e6
    note = client.add_notification("Sending the recording…", f"{path.name} ({size_mb:.1f} MB)", loading=True,
                                   with_close_button=False)  # fmt: skip
    with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        client.send_file_download(path.name, data, save_immediately=True)  # type: ignore[arg-type]

    def sent() -> None:
        note.title, note.loading, note.with_close_button, note.auto_close_seconds = "Recording sent", False, True, 8.0

    threading.Timer(0.5 + size_mb / SEND_MB_PER_S, sent).start()


def _finite(values: np.ndarray) -> np.ndarray:
    """Non-finite values as NaN (a gap in the plot): uPlot cannot draw inf."""
    return np.where(np.isfinite(values), values, np.nan)


def _us(value: float) -> str:
    return f"{value:.0f} µs" if math.isfinite(value) else "—"


class ControlPanel:
    """The page of one viser server, wired to a `LiveLoop` and a `LiveTelemetry`."""

    def __init__(self, server: viser.ViserServer, loop: LiveLoop, telemetry: LiveTelemetry,
                 recordings_dir: Path, rerun_url: str | None) -> None:  # fmt: skip
        self.server, self.loop, self.telemetry = server, loop, telemetry
        self.recordings_dir = recordings_dir
        self._rng = np.random.default_rng()
        self._history: collections.deque[tuple[float, float, float, float]] = collections.deque(
            maxlen=int(PLOT_WINDOW_S * RENDER_HZ))
        self._build_scene()
        self._build_gui(rerun_url)
        self._compare_views: dict[str, CompareView] = {}  # by robot, each built on its first switch to compare mode
        self._views = {self.loop.robot: self.robot}  # the single arm's view of each robot shown so far
        self._shown_robot = self.loop.robot
        self._shown_compare = False  # the mode the page shows (the loop switches at its next tick)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._render_loop, name="render", daemon=True)

    @property
    def compare_view(self) -> CompareView | None:
        """Compare mode's four arms of the robot the loop runs (None until first shown)."""
        return self._compare_views.get(self._shown_robot)

    # -- page -------------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        scene, sim = self.server.scene, self.loop.session.sim
        scene.set_up_direction("+z")
        self.floor = scene.add_grid("/floor", width=3.0, height=3.0, cell_size=0.1, section_size=0.5)
        self.robot = RobotView(scene, sim.model, sim.map.qpos, tool_site=self.loop.session.description.tool_site)
        self.tool = scene.add_frame("/tool", axes_length=0.1, axes_radius=0.005)
        goal = self.loop.goal
        self.gizmo = scene.add_transform_controls("/goal", scale=0.25, position=goal.p, wxyz=quat_from_matrix(goal.R),
                                                  depth_test=False)  # drawn through the arm, never hidden by it
        self.gizmo.on_update(lambda _event: self.on_gizmo_moved())
        self.server.initial_camera.position, self.server.initial_camera.look_at = CAMERA_POSITION, CAMERA_LOOK_AT

    def _build_gui(self, rerun_url: str | None) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        link = f"[Open the live plots in Rerun ↗]({rerun_url})" if rerun_url else "Rerun live stream off"
        self._link = link
        self.header = gui.add_markdown(self._header())
        self.status = gui.add_markdown("starting…")
        self.plot = gui.add_uplot(
            tuple(np.zeros(2) for _ in range(5)),
            (uplot.Series(label="t (s)"), uplot.Series(label="μ", stroke="#28aa5a", width=2, scale="mu"),
             uplot.Series(label="ε", stroke="#dc2828", width=1, scale="mu"),
             uplot.Series(label="V", stroke="#4287f5", width=2, scale="V"),
             uplot.Series(label="V̇", stroke="#e6781e", width=1, scale="Vdot")),
            scales={"x": uplot.Scale(time=False), "mu": uplot.Scale(auto=False, range=(0.0, 0.12)),
                    "V": uplot.Scale(auto=True), "Vdot": uplot.Scale(auto=True)},
            axes=(uplot.Axis(), uplot.Axis(scale="mu", label="μ"), uplot.Axis(scale="V", side=1, label="V (J)"),
                  uplot.Axis(scale="Vdot", side=1, label="V̇ (W)")),
            title="μ, V and V̇, last 10 s", aspect=2.0,
        )  # fmt: skip
        with gui.add_folder("Control"):
            self.controller = gui.add_dropdown("Controller", CONTROLLER_NAMES, initial_value=self.loop.controller_name)
            self.controller.on_update(lambda _e: self._on_controller())
            self.compare = gui.add_checkbox(
                "Compare", initial_value=False,
                hint="the four controllers side by side, 1 m apart, from q₀ on one goal; the dropdown then selects the "
                     "arm whose ledger shows and that stays on leaving")  # fmt: skip
            self.compare.on_update(lambda _e: self.loop.set_compare(bool(self.compare.value)))
            self.sliders = {}
            for spec in SLIDERS:
                handle = gui.add_slider(spec.label, min=spec.low, max=spec.high, step=spec.step, hint=spec.hint,
                                        initial_value=spec.to_shown(getattr(self.loop.params, spec.field)))  # fmt: skip
                handle.on_update(lambda _e, spec=spec: self._on_param(spec))
                self.sliders[spec.field] = handle
            self.sliders["epsilon"].hint = epsilon_hint(self.loop.session)
        with gui.add_folder("Goal and arm"):
            robots = tuple(dict.fromkeys((*robot_names(), self.loop.robot)))
            self.robot_choice = gui.add_dropdown("Robot", robots, initial_value=self.loop.robot,
                                                 hint="the arm, applied at the next Reset (at its q₀, toward the same "
                                                      "goal preset's goal)")  # fmt: skip
            self.robot_choice.on_update(lambda _e: self._on_robot())
            self.preset = gui.add_dropdown("Goal preset", tuple(PRESETS), initial_value=self._initial_preset())
            self.preset.on_update(lambda _e: self._on_preset())
            self.goal_to_tool_button = gui.add_button("Goal to tool", hint="the goal (and its gizmo) to the tool's pose")
            self.goal_to_tool_button.on_click(lambda _e: self._on_goal_to_tool())
            self.reset_view_button = gui.add_button("Reset view", hint="this tab's camera back to the initial view")
            self.reset_view_button.on_click(lambda event: self._on_reset_view(event.client))
            self.reset_button = gui.add_button("Reset", hint="arm to q₀, reference to its start pose, goal kept")
            self.reset_button.on_click(lambda _e: self.loop.reset())
            self.pause_button = gui.add_button("Pause")
            self.pause_button.on_click(lambda _e: self._on_pause(True))
            self.resume_button = gui.add_button("Resume", disabled=True)
            self.resume_button.on_click(lambda _e: self._on_pause(False))
            self.push_direction = gui.add_dropdown("Push direction", tuple(PUSH_DIRECTIONS), initial_value="random")
            self.push_direction.on_update(lambda _e: self._check_option(self.push_direction, "random"))
            limit, hint = push_limit(self.loop.session)
            self.push_force = gui.add_slider("Push force (N)", min=0.0, max=limit, step=1.0,
                                             initial_value=min(30.0, limit), hint=hint)  # fmt: skip
            self.push_force.on_update(lambda _e: self._clamp_slider(self.push_force, 0.0, self.push_force.max,
                                                                           min(30.0, self.push_force.max)))
            self.push_button = gui.add_button("Push", hint=f"a force on the tool for {PUSH_DURATION_S} s")
            self.push_button.on_click(lambda _e: self._on_push())
        self.interaction = InteractionPanel(self.server, self.loop, self.robot)  # ledger, mouse spring, plant
        with gui.add_folder("Recording"):
            self.start_button = gui.add_button("Start recording", hint="a fresh .rrd, separate from the live stream")
            self.start_button.on_click(lambda _e: self._on_start_recording())
            self.stop_button = gui.add_button("Stop recording", disabled=True, hint="save and download the .rrd")
            self.stop_button.on_click(lambda event: self._on_stop_recording(event.client))
        with gui.add_folder("Notices"):  # last: its height changes, so nothing below it moves
            self.notices = gui.add_markdown("")

    def _header(self) -> str:
        return f"**passivity-cbf** · {self.loop.session.description.title} in MuJoCo · {self._link}"

    def _on_robot(self) -> None:
        name = self._check_option(self.robot_choice, self.loop.robot)
        if name is not None and not self.loop.set_robot(name):
            self.robot_choice.value = self.loop.robot

    def _show_robot(self) -> None:
        """Render thread: draw the robot the loop now runs (its single view and, in compare mode, its four arms),
        hide the last one's, and move the gizmo to the new goal."""
        old = self._shown_robot
        self._shown_robot = name = self.loop.robot
        session = self.loop.session
        if name not in self._views:
            view = RobotView(self.server.scene, session.sim.model, session.sim.map.qpos,
                             tool_site=session.description.tool_site, root=f"/robot_{len(self._views)}")  # fmt: skip
            self._views[name] = view
            self.interaction.add_single_drag(view)
        self.robot.set_visible(False)
        self.robot = self._views[name]
        self.robot.set_visible(not self._shown_compare)
        self.interaction.use_single_drag(self.robot)
        if old in self._compare_views:
            self._compare_views[old].hide()
        if self._shown_compare:
            self._shown_compare = False
            self._show_compare(True)
        goal = self.loop.goal
        self.gizmo.position, self.gizmo.wxyz = goal.p, quat_from_matrix(goal.R)
        self._history.clear()  # the plot starts over with the new arm
        self.interaction.set_robot(session.description, session.sim.plant_config.torque_limits)
        self.sliders["epsilon"].hint = epsilon_hint(session)
        if self.robot_choice.value != name:
            self.robot_choice.value = name
        self.header.content = self._header()  # last: the page names the new robot once all of it is drawn

    def _initial_preset(self) -> str:
        by_scenario = {name: label for label, name in PRESETS.items()}
        return by_scenario.get(self.loop.session.scenario.name, next(iter(PRESETS)))

    # -- validation helpers -------------------------------------------------------------------------

    def _clamp_slider(self, handle: viser.GuiSliderHandle, low: float, high: float, fallback: float) -> float | None:
        """The slider's value if in range; otherwise set it to the clamped value (which fires its
        callback again) with a notice, and return None."""
        raw = handle.value
        value = float(np.clip(raw, low, high)) if isinstance(raw, (int, float)) and math.isfinite(raw) else fallback
        if value == raw:
            return value
        self.loop.notify(f"{handle.label}: {raw!r} is outside [{low:g}, {high:g}]; set to {value:g}", "WARN")
        handle.value = value
        return None

    def _check_option(self, handle: viser.GuiDropdownHandle, fallback: str) -> str | None:
        """The dropdown's value if it is one of its options; otherwise revert it with a notice."""
        if handle.value in handle.options:
            return handle.value
        self.loop.notify(f"{handle.label}: {handle.value!r} is not an option; back to {fallback!r}", "WARN")
        handle.value = fallback
        return None

    # -- callbacks (viser's thread pool) ------------------------------------------------------------

    def _on_controller(self) -> None:
        name = self._check_option(self.controller, self.loop.controller_name)
        if name is not None:
            self.loop.set_controller(name)

    def _on_param(self, spec: SliderSpec) -> None:
        handle = self.sliders[spec.field]
        current = spec.to_shown(getattr(self.loop.params, spec.field))
        shown = self._clamp_slider(handle, spec.low, spec.high, current)
        if shown is None:
            return
        try:
            self.loop.update_params(**{spec.field: spec.to_param(shown)})
        except ParamError as err:
            self.loop.notify(f"{spec.label}: {err}; kept {current:g}", "WARN")
            handle.value = current

    def _on_preset(self) -> None:
        label = self._check_option(self.preset, self._initial_preset())
        if label is None:
            return
        s = get_scenario(PRESETS[label], self.loop.session.scenario.robot)
        self._move_goal(Goal.from_rpy(s.goal_rpy, s.goal_position))
        self.loop.notify(f"goal preset: {label}")

    def _on_goal_to_tool(self) -> None:
        tick = self.loop.latest
        if tick is None:
            return
        self._move_goal(Goal(R=tick.tool_R.copy(), p=tick.tool_p.copy()))
        self.loop.notify("goal → the tool's pose")

    def _move_goal(self, goal: Goal) -> None:
        """Make `goal` the goal and put the gizmo (in every tab) there."""
        self.gizmo.position, self.gizmo.wxyz = goal.p, quat_from_matrix(goal.R)
        self.loop.set_goal(goal)

    def _on_reset_view(self, client: viser.ClientHandle | None) -> None:
        """This tab's camera back to the mode's initial view (compare mode's shows the four arms)."""
        if client is None:
            return
        initial = self.server.initial_camera
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position, client.camera.look_at = initial.position, initial.look_at

    def on_gizmo_moved(self) -> None:
        """Validate the gizmo pose a client sent (clamp or reject with a notice) and make it the goal."""
        goal, notice = clamp_goal(np.array(self.gizmo.position), np.array(self.gizmo.wxyz))
        if notice is not None:  # put the gizmo (in every tab) where the goal really is
            self.loop.notify(notice, "WARN")
            goal = goal or self.loop.goal
            self.gizmo.position, self.gizmo.wxyz = goal.p, quat_from_matrix(goal.R)
        self.loop.set_goal(goal)

    def _on_pause(self, paused: bool) -> None:
        self.loop.pause(paused)
        self.pause_button.disabled, self.resume_button.disabled = paused, not paused

    def _on_push(self) -> None:
        direction = PUSH_DIRECTIONS.get(self.push_direction.value)
        if direction is None:
            direction = self._rng.normal(size=3)
        direction = np.asarray(direction, dtype=float)
        force = min(float(self.push_force.value), push_limit(self.loop.session)[0])  # the plant may have just changed
        self.loop.push(force * direction / np.linalg.norm(direction), PUSH_DURATION_S)

    def _on_start_recording(self) -> None:
        if self.telemetry.start_recording(self.recordings_dir) is not None:
            self.loop.notify("recording started")
        self.start_button.disabled, self.stop_button.disabled = True, False

    def _on_stop_recording(self, client: viser.ClientHandle | None) -> None:
        """Finish the recording and send its file to the tab that asked (any tab may ask)."""
        path = self.save_recording()
        if path is None or client is None:
            return
        try:
            send_file(client, path)
        except Exception as err:  # the tab closed in between: the file is saved anyway
            self.loop.notify(f"download to the tab failed ({err}); the file is saved", "WARN")

    def save_recording(self) -> Path | None:
        """Finish the open recording, if any (also called at shutdown); its path."""
        path = self.telemetry.stop_recording()
        self.start_button.disabled, self.stop_button.disabled = False, True
        if path is not None:
            self.loop.notify(f"recording saved: {path} ({path.stat().st_size / 1e6:.1f} MB)")
        return path

    # -- render thread ------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def _render_loop(self) -> None:
        frame, last, failed = 0, None, ""
        while not self._stop.wait(1.0 / RENDER_HZ):
            tick = self.loop.latest
            try:
                if self.loop.robot != self._shown_robot:
                    self._show_robot()
                if self.loop.compare != self._shown_compare:
                    self._show_compare(self.loop.compare)
                with self.server.atomic():
                    if self._shown_compare and self.compare_view is not None:
                        if frame % COMPARE_FRAME_EVERY == 0:
                            self.compare_view.render()
                        if tick is not None:
                            self.interaction.render(tick, OFFSETS[tick.command.controller])
                    elif tick is not None and tick is not last:
                        self.render(tick)
                        last = tick
                    if frame % STATUS_EVERY == 0:
                        self.refresh_status(tick)
            except Exception as err:  # keep the page alive; say so once per distinct error
                if repr(err) != failed:
                    failed = repr(err)
                    self.loop.notify(f"page update failed: {err!r}", "ERROR")
            frame += 1

    def _show_compare(self, on: bool) -> None:
        """Switch the page to the mode the loop runs: four arms or one (render thread)."""
        if on and self.compare_view is None:
            self._compare_views[self._shown_robot] = CompareView(
                self.server, self.loop, self.interaction, self._history.maxlen or 300, self.plot.order + 0.5,
                prefix="/compare" if not self._compare_views else f"/compare_{len(self._compare_views)}")
        self._shown_compare = on
        self.robot.set_visible(not on)
        self.tool.visible = self.floor.visible = not on
        self.plot.visible = not on
        if self.compare_view is not None:
            self.compare_view.show(on, (CAMERA_POSITION, CAMERA_LOOK_AT))
        if self.compare.value != on:
            self.compare.value = on
        self.controller.value = self.loop.controller_name
        if not on:
            self._history.clear()

    def render(self, tick: Tick) -> None:
        """Pose the arm, the tool frame and the reference ghost at `tick`; tint by μ/ε."""
        epsilon = self.loop.params.epsilon
        self.robot.update(tick.q)
        self.robot.set_tint(singularity_tint(tick.command.mu, epsilon))
        self.robot.set_ghost(tick.reference.R, tick.reference.p)
        self.tool.position, self.tool.wxyz = tick.tool_p, quat_from_matrix(tick.tool_R)
        self._history.append((self.loop.clock, tick.command.mu, tick.command.V, tick.command.Vdot))
        self.interaction.render(tick)

    def follow_push_limit(self) -> None:
        """Render thread: the push slider's end and hint follow the plant the arm runs (`push_limit`), which a reset
        or a robot switch changes; a force above the new end comes down to it."""
        limit, hint = push_limit(self.loop.session)
        if self.push_force.max != limit:
            self.push_force.max, self.push_force.hint = limit, hint
            if float(self.push_force.value) > limit:
                self.push_force.value = limit

    def refresh_status(self, tick: Tick | None) -> None:
        """Status text, notices and the in-page plot."""
        self.follow_push_limit()
        epsilon = self.loop.params.epsilon
        notices = list(self.loop.notices)
        notice = notices[-1] if notices else None
        if self._shown_compare and self.compare_view is not None:
            lines = "  \n".join(self.interaction.status_lines(tick))
            table = compare_status_markdown(self.compare_view.ticks(), self.loop.stats(), self.loop.controller_name,
                                            epsilon, self.loop.session.control_rate, self.telemetry.recording, notice)
            self.status.content = f"{table}\n\n**Selected: {self.loop.controller_name}**  \n{lines}"
            self.compare_view.refresh()
        else:
            self.status.content = status_markdown(tick, self.loop.stats(), self.loop.controller_name, epsilon,
                                                  self.telemetry.recording, notice,
                                                  self.interaction.status_lines(tick))  # fmt: skip
        self.interaction.refresh()
        self.notices.content = "  \n".join(n.line() for n in reversed(notices))
        if len(self._history) >= 2:
            t, mu, V, Vdot = (np.array(column) for column in zip(*self._history))
            self.plot.data = (t, _finite(mu), np.full_like(t, epsilon), _finite(V), _finite(Vdot))

