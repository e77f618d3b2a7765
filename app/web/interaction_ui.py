"""The page's interaction pieces: the mouse spring on the arm, the arrow of the estimated external force at the
tool, the passivity ledger's plot and status, and the plant (model error, torque limits) controls. `ControlPanel` builds one `InteractionPanel` and calls
its `render` / `refresh` / `status_lines`; everything else about these features lives here.

Mouse spring (physics in `app/world/drag.py`): Ctrl + left-drag on any link of the arm grabs the point under the
cursor; Ctrl + Shift + left-drag also holds the link's orientation. Plain drags orbit the camera (viser
only routes a drag to a node's callback when its modifier matches). The grab point is taken in the
body's frame from the pose the page showed when it was grabbed; the cursor target follows viser's drag
plane (camera-aligned, through the grab point). The last grab wins across tabs: another tab's updates
and release are ignored once a newer grab started; a tab that closes lets go of its grab; a reset lets
go too (the session ignores the rest of that grab).

Viser callbacks here are `async`: viser awaits them on its event loop in order (its thread-pooled sync
callbacks may run out of order), and each one only does arithmetic and a `LiveLoop` request.
"""

from __future__ import annotations

import collections
import itertools
import threading

import numpy as np
import viser
import viser.uplot as uplot

from ..world.drag import MAX_FORCE_N, Spring
from ..world.plant import PlantError, PlantOptions
from ..world.robots import Robot
from ..world.session import Session, Tick, motor_limits_option
from .live_loop import LiveLoop
from .robot_view import RobotView

SPRING_RGB = (255, 140, 0)
FORCE_RGB = (200, 30, 160)
FORCE_ARROW_M_PER_N = 0.005  # arrow length per newton of estimated force (60 N: 0.3 m)
FORCE_ARROW_MIN_N = 1.0  # below this the arrow is hidden (the estimate of an unpushed arm is ~0.01 N)
LEDGER_WINDOW = 300  # plot points (10 s at the render rate)
MAX_PAGE_PAYLOAD_KG = 4.0  # the Gen3's rated payload; every guarantee held on 200 random goals at 1, 2, 3 and 4 kg (docs/guarantees.md)


class ForceArrow:
    """The observer's estimate of the external force at the tool (`Tick.external_force_estimate`), drawn as an
    arrow from the tool point: what the barrier rows feel of a push, the mouse spring or a payload."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.handle = server.scene.add_arrows("/external_force", np.zeros((1, 2, 3)), FORCE_RGB, shaft_radius=0.006,
                                              head_radius=0.015, head_length=0.03, visible=False)  # fmt: skip
        self.force = np.zeros(3)

    def render(self, tick: Tick, offset: np.ndarray | None = None) -> None:
        """Draw the estimate at `tick`'s tool point; `offset` is where that arm's base stands (compare mode)."""
        self.force = tick.external_force_estimate
        size = float(np.linalg.norm(self.force))
        if not (size >= FORCE_ARROW_MIN_N and np.isfinite(size)):
            if self.handle.visible:
                self.handle.visible = False
            return
        start = tick.tool_p if offset is None else tick.tool_p + offset
        self.handle.points = np.array([[start, start + FORCE_ARROW_M_PER_N * self.force]], dtype=np.float32)
        self.handle.visible = True

    def status(self) -> str:
        return f"**External force (estimated)** {np.linalg.norm(self.force):.1f} N at the tool"


class MouseDrag:
    """Ctrl(+Shift)-drag on the arm's meshes → `Spring` requests to the control loop.

    `arm` is the loop's arm number the view draws in compare mode (None: the single arm), `offset` where that
    arm's base stands on the page (m) and `root` the scene node the spring line goes under (the arm's frame)."""

    def __init__(self, server: viser.ViserServer, loop: LiveLoop, view: RobotView, arm: int | None = None,
                 offset: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
                 root: str = "") -> None:  # fmt: skip
        self.loop, self.view, self.arm = loop, view, arm
        self.offset = np.asarray(offset, dtype=float)
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._grab: tuple[int, Spring] | None = None  # (client id, spring) of the newest grab
        for body, meshes in view.body_meshes.items():
            for mesh in meshes:
                for modifier in ("cmd/ctrl", "cmd/ctrl+shift"):
                    mesh.on_drag("left", modifier=modifier)(self._handler(body))
        server.on_client_disconnect(self._on_disconnect)
        self.line = server.scene.add_line_segments(f"{root}/drag/spring", np.zeros((1, 2, 3)), SPRING_RGB,
                                                   thickness=0.004, visible=False)  # fmt: skip

    def _session(self) -> Session | None:
        """The session this view's arm runs in, or None while the loop is in the other mode."""
        arms = self.loop.arms
        if self.arm is None:
            return None if self.loop.compare else arms[0].session
        return arms[self.arm].session if self.loop.compare and self.arm < len(arms) else None

    def _handler(self, body: int):  # noqa: ANN202
        async def on_drag(event: viser.SceneNodeDragEvent) -> None:
            """Runs on viser's event loop, in phase order."""
            if event.phase == "start":
                point = np.array(event.start_position) - self.offset
                self.grab(event.client_id, body, point, event.modifier == "cmd/ctrl+shift")
            elif event.phase == "update":
                self.move(event.client_id, np.array(event.end_position) - self.offset)
            else:
                self.release(event.client_id)

        return on_drag

    def grab(self, client_id: int, body: int, point: np.ndarray, rotational: bool = False) -> Spring:
        """A new grab of `body` at `point` (as drawn on the page, in the arm's base frame); it replaces any other."""
        d = self.view.data
        R, origin = d.xmat[body].reshape(3, 3).copy(), d.xpos[body].copy()
        spring = Spring(next(self._ids), body, R.T @ (point - origin), point.copy(), rotational)
        with self._lock:
            self._grab = (client_id, spring)
        self.loop.drag(spring, self.arm)
        return spring

    def move(self, client_id: int, target: np.ndarray) -> None:
        """The owner's cursor moved (non-finite targets and other tabs' stale drags are ignored)."""
        with self._lock:
            if self._grab is None or self._grab[0] != client_id or not np.all(np.isfinite(target)):
                return
            old = self._grab[1]
            spring = Spring(old.grab_id, old.body, old.local_point, target.copy(), old.rotational)
            self._grab = (client_id, spring)
        self.loop.drag(spring, self.arm)

    def release(self, client_id: int) -> None:
        """Mouse up (or viser's cancel) in the owner's tab."""
        with self._lock:
            if self._grab is None or self._grab[0] != client_id:
                return
            self._grab = None
        self.loop.drag(None, self.arm)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self.release(client.client_id)

    def render(self) -> str | None:
        """Draw the spring from the grab point to the cursor while it acts; its status line (None if idle)."""
        session = self._session()
        reading = session.sim.drag_reading if session is not None else None
        if reading is None:
            if self.line.visible:
                self.line.visible = False
            return None
        self.line.points = np.array([[reading.point, reading.target]])
        self.line.visible = True
        capped = f" (capped at {MAX_FORCE_N:.0f} N)" if reading.uncapped_force_N > MAX_FORCE_N else ""
        arm = f" on {session.controller_name}" if self.arm is not None else ""
        return f"**Drag** {np.linalg.norm(reading.force):.1f} N{capped}{arm}"


DRAG_HINT = "**Drag** Ctrl + drag a link (Shift: hold its orientation too)"


class InteractionPanel:
    """The "Passivity and plant" folder, the mouse spring and their status lines."""

    def __init__(self, server: viser.ViserServer, loop: LiveLoop, view: RobotView) -> None:
        self.loop = loop
        self.server = server
        self.drags = [MouseDrag(server, loop, view)]  # compare mode adds one per arm (`add_drag`)
        self._single = {id(view): self.drags[0]}  # each robot's single-arm view's spring
        self._drag = self.drags[0]
        self.max_payload_kg = min(MAX_PAGE_PAYLOAD_KG, loop.session.description.max_payload_kg)
        self.arrow = ForceArrow(server)
        self._history: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=LEDGER_WINDOW)
        self._max_margin = -np.inf
        self._drag_line = ""
        gui = server.gui
        with gui.add_folder("Passivity and plant"):
            self.plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2), np.zeros(2)),
                (uplot.Series(label="t (s)"), uplot.Series(label="S supplied (J)", stroke="#e68a1e", width=2),
                 uplot.Series(label="L margin (J)", stroke="#8e44ad", width=2)),
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
                title="Passivity ledger: L = V − V(t₀) − S ≤ 0", aspect=2.5,
            )  # fmt: skip
            self.reset_ledger = gui.add_button("Reset ledger", hint="restart S and L at the current state")
            self.reset_ledger.on_click(lambda _e: self.loop.restart_ledger())
            plant = loop.session.sim.plant
            self.payload = gui.add_slider("Payload (kg)", min=0.0, max=self.max_payload_kg, step=0.1,
                                          initial_value=plant.payload_kg,
                                          hint="")  # `set_robot` writes the arm's figures
            self.damping = gui.add_slider("Joint damping", min=0.0, max=2.0, step=0.05, initial_value=plant.joint_damping,
                                          hint="N·m·s/rad on every joint, plant only; at the next reset")  # fmt: skip
            self.friction = gui.add_slider("Joint friction", min=0.0, max=2.0, step=0.05,
                                           initial_value=plant.joint_friction,
                                           hint="dry friction, N·m on every joint, plant only; at the next reset")  # fmt: skip
            self.limits = gui.add_checkbox("Motor torque limits", initial_value=plant.torque_limits is not None, hint="")
        self._plant_handles = (self.payload, self.damping, self.friction, self.limits)
        self.set_robot(loop.session.description, loop.session.sim.plant_config.torque_limits)
        self._requested = plant
        for handle in self._plant_handles:
            handle.on_update(lambda _e: self._on_plant())

    def _on_plant(self) -> None:
        """Validate the page's plant controls (viser does not) and ask for them at the next reset."""
        try:
            if not float(self.payload.value) <= self.max_payload_kg:
                raise PlantError("payload_kg", f"the page offers at most {self.max_payload_kg:g} kg for this arm")
            options = PlantOptions(payload_kg=float(self.payload.value), joint_damping=float(self.damping.value),
                                   joint_friction=float(self.friction.value),
                                   torque_limits=motor_limits_option(self.loop.robot) if self.limits.value else None)  # fmt: skip
        except (PlantError, TypeError, ValueError) as err:
            self.loop.notify(f"plant controls: {err}; kept {self._requested.describe()}", "WARN")
            old = self._requested
            self.payload.value, self.damping.value, self.friction.value = old.payload_kg, old.joint_damping, old.joint_friction
            self.limits.value = old.torque_limits is not None
            return
        if options != self._requested:
            self._requested = options
            self.loop.set_plant(options)

    @property
    def drag(self) -> MouseDrag:
        """The single arm's mouse spring."""
        return self._drag

    def add_single_drag(self, view: RobotView) -> None:
        """The mouse spring of another robot's single-arm view."""
        self._single[id(view)] = drag = MouseDrag(self.server, self.loop, view)
        self.drags.append(drag)

    def use_single_drag(self, view: RobotView) -> None:
        """`view`'s spring becomes the single arm's (`drag`)."""
        self._drag = self._single[id(view)]

    def set_robot(self, robot: Robot, torque_limits: np.ndarray) -> None:
        """The arm's own figures on its plant controls (at start and, in the render thread, after a robot switch):
        the payload slider ends at its rated payload, the hints name its payload and its motors' limits (N·m)."""
        self.max_payload_kg = min(MAX_PAGE_PAYLOAD_KG, robot.max_payload_kg)
        self.payload.max = self.max_payload_kg
        if float(self.payload.value) > self.max_payload_kg:
            self.payload.value = self.max_payload_kg
        self.payload.hint = (f"point mass at the tool, plant only, applied at the next reset; at most the {robot.title}'s "
                             f"rated payload, {self.max_payload_kg:g} kg (the studies: docs/guarantees.md, docs/robots.md)")
        limits = ", ".join(f"{x:g}" for x in torque_limits)
        self.limits.hint = f"clamp the motors at the {robot.title}'s torque limits ({limits} N·m, its MJCF); next reset"

    def add_drag(self, drag: MouseDrag) -> None:
        """Another arm's mouse spring (compare mode): drawn and reported with the others."""
        self.drags.append(drag)

    def render(self, tick: Tick, offset: np.ndarray | None = None) -> None:
        """Render thread, every frame: the spring lines and one plot point; `offset` is where the tick's arm
        stands on the page (compare mode)."""
        lines = [line for line in (drag.render() for drag in self.drags) if line is not None]
        self._drag_line = lines[0] if lines else DRAG_HINT
        self.arrow.render(tick, offset)
        self._history.append((self.loop.clock, tick.supplied_energy, tick.passivity_margin))

    def refresh(self) -> None:
        """Render thread, a few times a second: the ledger plot."""
        if len(self._history) >= 2:
            t, S, L = (np.array(column) for column in zip(*self._history))
            self.plot.data = (t, np.where(np.isfinite(S), S, np.nan), np.where(np.isfinite(L), L, np.nan))

    def status_lines(self, tick: Tick | None) -> list[str]:
        """Four lines for the status panel: ledger, drag, external force, plant."""
        ledger = self.loop.session.ledger
        if tick is None:
            lines = ["**Ledger** —"]
        else:
            lines = [f"**Ledger** S {tick.supplied_energy:.4g} J, L {tick.passivity_margin:.3g} J, "
                     f"max L {ledger.max_margin:.3g} J ({ledger.max_margin_rel:.2g} of the energy in play)"]  # fmt: skip
        lines.append(self._drag_line or DRAG_HINT)
        lines.append(self.arrow.status())
        plant = self.loop.session.sim.plant
        pending = "" if self._requested == plant else " · **changes at the next reset**"
        saturated = f", saturated {self.loop.saturated_ticks} ticks" if plant.torque_limits else ""
        session = self.loop.session
        learnt = (f" · model carries {session.robot.payload:g} kg (estimate {session.payload.mass:.2f} kg)"
                  if session.robot.payload else "")  # fmt: skip
        lines.append(f"**Plant** {'ideal (= model)' if plant.ideal else plant.describe()}{saturated}{learnt}{pending}")
        return lines
