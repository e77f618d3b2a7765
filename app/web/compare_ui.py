"""The page's compare mode: four arms in a row, one per controller, their status table and overlaid plot.

The arms stand 1 m apart along −x with `proposed` (the last controller) at the origin, where the single arm
stands, so the one goal gizmo is that arm's goal and the others' goals are the same pose relative to their own
bases (drawn as small frames). Each arm is a `RobotView` under its own scene frame, labelled with its
controller and tinted by its own μ/ε; Ctrl-drag grabs whichever arm is clicked. The views are built on the
first switch to compare mode and hidden, not removed, when it ends. `ControlPanel` calls `show`, `render`
and `refresh` from its render thread.
"""

from __future__ import annotations

import collections
import math

import numpy as np
import viser
from PIL import Image, ImageDraw, ImageFont
import viser.uplot as uplot

from controllers import CONTROLLER_NAMES

from ..palette import CONTROLLER_COLORS, EPSILON_COLOR, hex_color
from ..world.session import Tick
from .interaction_ui import InteractionPanel, MouseDrag
from .live_loop import LiveLoop, LoopStats, Notice
from .robot_view import RobotView, quat_from_matrix, singularity_tint

ARM_SPACING_M = 1.0
OFFSETS = {name: np.array([(i - len(CONTROLLER_NAMES) + 1) * ARM_SPACING_M, 0.0, 0.0])
           for i, name in enumerate(CONTROLLER_NAMES)}  # fmt: skip
CAMERA_POSITION, CAMERA_LOOK_AT = (-0.65, -2.55, 1.9), (-0.9, 0.7, 0.25)  # the four arms in view (m)


LABEL_WIDTH_M = 0.6
FACING_MINUS_Y = (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0)  # the plate upright and readable from −y (the camera)


def name_plate(name: str, size: tuple[int, int] = (480, 120)) -> np.ndarray:
    """The controller's name in its colour on a light plate (RGB), the label in front of its arm's base (a
    textured quad: framed in the controller's colour, the legend of the page's plot)."""
    image = Image.new("RGB", size, (245, 245, 245))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=int(size[1] * 0.55))
    draw.rectangle((0, 0, size[0] - 1, size[1] - 1), outline=CONTROLLER_COLORS[name], width=6)
    draw.text((size[0] / 2, size[1] / 2), name, fill=CONTROLLER_COLORS[name], font=font, anchor="mm")
    return np.asarray(image)


def compare_status_markdown(ticks: dict[str, Tick | None], stats: LoopStats, selected: str, epsilon: float,
                            control_rate: float, recording: bool, notice: Notice | None = None) -> str:  # fmt: skip
    """The status panel in compare mode: the loop on two lines, then a table with one column a controller."""
    arms = {arm.controller: arm for arm in stats.arms}
    names = [name for name in CONTROLLER_NAMES if name in arms]
    behind = stats.rate_hz < 0.98 * control_rate and not stats.paused
    held = (f"  ·  ⚠ **four arms hold {stats.rate_hz:.0f} of {control_rate:.0f} Hz here** (a tick takes "
            f"{_us(stats.tick_median_us)}): the simulation runs slower than real time") if behind else ""  # fmt: skip
    paused = "  ·  **paused**" if stats.paused else ""
    lines = [f"**Compare** four controllers, one goal; selected `{selected}`{paused}",
             f"**Loop** {stats.rate_hz:.0f} Hz, real-time factor {stats.realtime_factor:.2f}, tick median "
             f"{_us(stats.tick_median_us)}, p99 {_us(stats.tick_p99_us)}{held}", ""]  # fmt: skip

    def cell(name: str, show) -> str:  # noqa: ANN001
        tick = ticks.get(name)
        return show(tick) if tick is not None else "—"

    def mu(tick: Tick) -> str:
        ratio = tick.command.mu / epsilon
        return f"{ratio:.2f} ε{' **⚠**' if ratio < 1.0 - 1e-3 else ''}"  # not for round-off at μ = ε

    def qp(tick: Tick) -> str:
        c = tick.command
        return "—" if c.qp_status in ("", "n/a") else f"{c.qp_status}{' (fallback)' if c.fallback else ''}"

    rows = [
        ("μ", lambda n: cell(n, mu)),
        ("V (J)", lambda n: cell(n, lambda t: f"{t.command.V:.3g}")),
        ("V̇ (W)", lambda n: cell(n, lambda t: f"{t.command.Vdot:.2g}")),
        ("QP", lambda n: cell(n, qp)),
        ("resets", lambda n: f"**{arms[n].resets}**" if arms[n].resets else "0"),
        ("step (µs)", lambda n: f"{_us(arms[n].step_median_us, unit='')} / {_us(arms[n].step_p99_us, unit='')}"),
    ]  # fmt: skip
    header = " | ".join(f"**{n}**" if n == selected else n for n in names)
    lines += [f"| | {header} |", "|---|" + "---|" * len(names)]
    lines += [f"| {label} | " + " | ".join(show(n) for n in names) + " |" for label, show in rows]
    lines += ["", f"step: median / p99 over the last second; ticks {stats.ticks}, dropped {stats.dropped_ticks}"
                  f"{'  ·  **recording**' if recording else ''}"]  # fmt: skip
    if notice is not None:
        lines.append(notice.line())
    return "\n".join(line if line.startswith("|") or not line else line + "  " for line in lines)


def _us(value: float, unit: str = " µs") -> str:
    return f"{value:.0f}{unit}" if math.isfinite(value) else "—"


class CompareView:
    """The four arms, their labels, goals and status; built hidden, shown by `show(True)`."""

    def __init__(self, server: viser.ViserServer, loop: LiveLoop, interaction: InteractionPanel, history: int,
                 plot_order: float, prefix: str = "/compare") -> None:  # fmt: skip
        """`history` is the plot's length in render frames, `plot_order` its place in the panel (viser's order),
        `prefix` the scene node its arms go under (one per robot the page has shown)."""
        self.server, self.loop = server, loop
        scene, sim = server.scene, loop.session.sim
        self.frames: dict[str, viser.FrameHandle] = {}
        self.views: dict[str, RobotView] = {}
        self.tools: dict[str, viser.FrameHandle] = {}
        self.goals: dict[str, viser.FrameHandle] = {}
        centre = np.mean(list(OFFSETS.values()), axis=0)
        self.floor = scene.add_grid(f"{prefix}/floor", width=len(OFFSETS) * ARM_SPACING_M + 2.0, height=3.0,
                                    cell_size=0.1, section_size=0.5, position=centre, visible=False)  # fmt: skip
        for i, name in enumerate(CONTROLLER_NAMES):
            root = f"{prefix}/{name}"
            self.frames[name] = scene.add_frame(root, show_axes=False, position=OFFSETS[name], visible=False)
            self.views[name] = RobotView(scene, sim.model, sim.map.qpos, tool_site=loop.session.description.tool_site,
                                         root=f"{root}/robot", shadows=False, coarse=True)  # fmt: skip
            scene.add_image(f"{root}/label", name_plate(name), LABEL_WIDTH_M, LABEL_WIDTH_M / 4, format="png",
                            position=(0.0, -0.35, 0.06), wxyz=FACING_MINUS_Y, cast_shadow=False,
                            receive_shadow=False)  # fmt: skip
            self.tools[name] = scene.add_frame(f"{root}/tool", axes_length=0.08, axes_radius=0.004)
            self.goals[name] = scene.add_frame(f"{root}/goal", axes_length=0.12, axes_radius=0.006)
            interaction.add_drag(MouseDrag(server, loop, self.views[name], arm=i, offset=OFFSETS[name], root=root))
        self._goal: tuple[float, ...] | None = None  # the goal the markers show (resent only when it moves)
        self._history: collections.deque[tuple[float, ...]] = collections.deque(maxlen=history)
        self.plot = server.gui.add_uplot(
            tuple(np.zeros(2) for _ in range(2 + 2 * len(CONTROLLER_NAMES))),
            (uplot.Series(label="t (s)"),
             *(uplot.Series(label=f"μ {n}", stroke=hex_color(CONTROLLER_COLORS[n]), width=2, scale="mu")
               for n in CONTROLLER_NAMES),
             uplot.Series(label="ε", stroke=hex_color(EPSILON_COLOR), width=1, dash=(6, 4), scale="mu"),
             *(uplot.Series(label=f"V {n}", stroke=hex_color(CONTROLLER_COLORS[n]), width=1, dash=(3, 3), scale="V")
               for n in CONTROLLER_NAMES)),
            scales={"x": uplot.Scale(time=False), "mu": uplot.Scale(auto=False, range=(0.0, 0.12)),
                    "V": uplot.Scale(auto=True)},
            axes=(uplot.Axis(), uplot.Axis(scale="mu", label="μ (solid)"),
                  uplot.Axis(scale="V", side=1, label="V, J (dashed)")),
            title="Compare: μ (solid) with ε and V (dashed), last 10 s", aspect=1.6, visible=False, order=plot_order,
        )  # fmt: skip

    def show(self, on: bool, single_camera: tuple[tuple[float, ...], tuple[float, ...]]) -> None:
        """Show the four arms and the compare plot (or hide them); every tab's camera, and the one a new tab
        starts with, moves to the row (or back to `single_camera`: position, look-at)."""
        for frame in self.frames.values():
            frame.visible = on
        self.floor.visible = self.plot.visible = on
        self._history.clear()
        position, look_at = (CAMERA_POSITION, CAMERA_LOOK_AT) if on else single_camera
        self.server.initial_camera.position, self.server.initial_camera.look_at = position, look_at
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position, client.camera.look_at = position, look_at

    def hide(self) -> None:
        """Hide the arms and the plot (another robot's compare view takes over), cameras untouched."""
        for frame in self.frames.values():
            frame.visible = False
        self.floor.visible = self.plot.visible = False

    def ticks(self) -> dict[str, Tick | None]:
        """Each arm's latest tick, by controller."""
        return {arm.label: arm.latest for arm in self.loop.arms if arm.label is not None}

    def render(self) -> dict[str, Tick | None]:
        """Pose, tint and label each arm at its latest tick, and add one plot point; the ticks drawn."""
        ticks = self.ticks()
        epsilon = self.loop.params.epsilon
        for name, tick in ticks.items():
            if tick is None:
                continue
            view = self.views[name]
            view.update(tick.q)
            view.set_tint(singularity_tint(tick.command.mu, epsilon))
            view.set_ghost(tick.reference.R, tick.reference.p)
            self.tools[name].position, self.tools[name].wxyz = tick.tool_p, quat_from_matrix(tick.tool_R)
        goal = self.loop.goal
        if (key := (*goal.p, *goal.R.ravel())) != self._goal:
            self._goal = key
            for marker in self.goals.values():
                marker.position, marker.wxyz = goal.p, quat_from_matrix(goal.R)
        if all(tick is not None for tick in ticks.values()) and len(ticks) == len(CONTROLLER_NAMES):
            mus = [ticks[n].command.mu for n in CONTROLLER_NAMES]
            Vs = [ticks[n].command.V for n in CONTROLLER_NAMES]
            self._history.append((self.loop.clock, *mus, epsilon, *Vs))
        return ticks

    def refresh(self) -> None:
        """The overlaid plot (a few times a second)."""
        if len(self._history) >= 2:
            columns = [np.array(column) for column in zip(*self._history)]
            self.plot.data = tuple(np.where(np.isfinite(c), c, np.nan) for c in columns)
