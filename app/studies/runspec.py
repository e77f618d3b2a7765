"""One headless run as data: `RunSpec` says what to simulate, `execute` runs it and returns its summary.

`passivity-cbf run` builds a RunSpec from its options and `sweep` workers build many; both call `execute`,
so a sweep row holds exactly what `run` reports for the same spec, and `RunSpec.command()` is the `run`
command line that reproduces it. A new plant or controller option (payload, joint friction, torque limits)
is a new field with a default, its line in `argv` and its use in `session`; `key` hashes only the fields
that differ from their defaults, so adding a field keeps every existing key (and a sweep's resume) valid.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from controllers import CONTROLLER_NAMES, Goal, ParamError, Params

from ..world.plant import PlantError, PlantOptions
from ..world.robots import DEFAULT_ROBOT, SCENARIO_NAMES, RobotError, get_scenario, load_robot
from ..world.session import (MAX_PUSH_DURATION, MAX_PUSH_FORCE, Session, Tick, check_push, check_torque_limits,
                             plant_substeps)
from ..world.sim import INTEGRATORS
from .experiment import Drag, Push

Vec3 = tuple[float, float, float]
_PARAMS = Params()


class SpecError(ValueError):
    """A RunSpec field is invalid; `option` is the `run` command-line option that sets it."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one run. Positions m (base frame), angles rad, times s, rates Hz.

    `goal_position`/`goal_rpy` None: the scenario's goal. Validated on construction (SpecError)."""

    controller: str = "proposed"
    scenario: str = "paper"
    robot: str = DEFAULT_ROBOT  # a name under assets/ or a robot folder (app/world/robots.py)
    goal_position: Vec3 | None = None
    goal_rpy: Vec3 | None = None
    epsilon: float = _PARAMS.epsilon
    w1: float = _PARAMS.w1
    w2: float = _PARAMS.w2
    kp_ref: float = _PARAMS.kp_ref
    kd_ref: float = _PARAMS.kd_ref
    duration: float = 10.0
    control_rate: float = 1000.0
    sim_dt: float = 0.001
    integrator: str = "rk4"  # how MuJoCo steps the plant (app/world/sim.py INTEGRATORS): RK4, whose error stays
    # below the 10 µJ the passivity ledger resolves (Euler's 1 ms step does not: docs/guarantees.md)
    pushes: tuple[Push, ...] = ()
    drags: tuple[Drag, ...] = ()
    payload_kg: float = 0.0  # the plant's model error (app/world/plant.py); the controller's model never changes
    joint_damping: float = 0.0
    joint_friction: float = 0.0
    torque_limits: str | None = None
    qp_torque_limits: bool = False  # the QP controllers' torque rows (the MJCF's motor limits)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLER_NAMES:
            raise SpecError("--controller", f"invalid choice {self.controller!r}")
        if self.scenario not in SCENARIO_NAMES:
            raise SpecError("--scenario", f"invalid choice {self.scenario!r}")
        try:
            load_robot(self.robot)
        except RobotError as err:
            raise SpecError("--robot", str(err)) from None
        for name, option in (("goal_position", "--goal"), ("goal_rpy", "--goal-rpy")):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _vec3(value, option))
        for name in ("epsilon", "w1", "w2", "kp_ref", "kd_ref", "duration", "control_rate", "sim_dt"):
            object.__setattr__(self, name, float(getattr(self, name)))
        try:
            self.params()
        except ParamError as err:
            raise SpecError(_option(err.field), str(err)) from None
        for name in ("duration", "control_rate", "sim_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SpecError(_option(name), f"must be positive, got {value}")
        if self.integrator not in INTEGRATORS:
            choices = ", ".join(INTEGRATORS)
            raise SpecError("--integrator", f"invalid choice {self.integrator!r}; choose one of {choices}")
        try:
            plant_substeps(self.control_rate, self.sim_dt)
        except ValueError as err:
            raise SpecError("--control-rate/--sim-dt", str(err)) from None
        pushes = tuple(_push(p, self.duration) for p in self.pushes)
        for a, b in zip(pushes, pushes[1:]):
            if b.t < a.t + a.duration:
                raise SpecError("--push", f"the push at {b.t} s starts before the one at {a.t} s ends")
        object.__setattr__(self, "pushes", pushes)
        drags = tuple(_drag(d, self.duration) for d in self.drags)
        for a, b in zip(drags, drags[1:]):
            if b.t < a.end:
                raise SpecError("--drag", f"the drag at {b.t} s starts before the one at {a.t} s lets go")
        object.__setattr__(self, "drags", drags)
        try:
            check_torque_limits(self.plant(), self.robot)
        except PlantError as err:
            raise SpecError(_option(err.field).replace("-kg", ""), str(err)) from None

    def plant(self) -> PlantOptions:
        return PlantOptions(payload_kg=self.payload_kg, joint_damping=self.joint_damping,
                            joint_friction=self.joint_friction, torque_limits=self.torque_limits)  # fmt: skip

    def params(self) -> Params:
        return Params(epsilon=self.epsilon, w1=self.w1, w2=self.w2, kp_ref=self.kp_ref, kd_ref=self.kd_ref)

    def goal(self) -> Goal:
        scenario = get_scenario(self.scenario, self.robot)
        position = self.goal_position if self.goal_position is not None else scenario.goal_position
        rpy = self.goal_rpy if self.goal_rpy is not None else scenario.goal_rpy
        return Goal.from_rpy(rpy, position)

    def session(self) -> Session:
        """A fresh session at the spec's initial state."""
        return Session(get_scenario(self.scenario, self.robot), controller_name=self.controller, params=self.params(),
                       control_rate=self.control_rate, sim_dt=self.sim_dt, integrator=self.integrator, goal=self.goal(),
                       plant=self.plant(), qp_torque_limits=self.qp_torque_limits)  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: tuples become lists, pushes dicts with the `Push` field names."""
        out = dataclasses.asdict(self)
        for name in ("goal_position", "goal_rpy"):
            out[name] = None if out[name] is None else list(out[name])
        out["pushes"] = [{"t": p.t, "force": list(p.force), "duration": p.duration} for p in self.pushes]
        out["drags"] = [dataclasses.asdict(d) | {"offset": list(d.offset)} for d in self.drags]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        pushes = tuple(Push(p["t"], tuple(p["force"]), p["duration"]) for p in data.get("pushes", ()))
        drags = tuple(Drag(**(d | {"offset": tuple(d["offset"])})) for d in data.get("drags") or ())
        rest = {k: v for k, v in data.items() if k not in ("pushes", "drags")}
        return cls(**rest, pushes=pushes, drags=drags)

    def key(self) -> str:
        """A stable 16-hex-digit hash of the fields that differ from their defaults.

        The integrator is measured against Euler, its default when keys were first written, so a key names the
        same run before and after the default became RK4 (earlier sweeps resume onto their own rows)."""
        default = RunSpec().to_dict() | {"integrator": "euler"}
        changed = {k: v for k, v in self.to_dict().items() if v != default[k]}
        text = json.dumps(changed, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def argv(self) -> list[str]:
        """The `passivity-cbf` arguments that run this spec alone (floats exact: Python's repr round-trips)."""
        args = ["run", "--controller", self.controller, "--scenario", self.scenario]
        if self.robot != DEFAULT_ROBOT:
            args += ["--robot", self.robot]
        if self.goal_position is not None:
            args += ["--goal", *map(repr, self.goal_position)]
        if self.goal_rpy is not None:
            args += ["--goal-rpy", *map(repr, self.goal_rpy)]
        for name in ("epsilon", "w1", "w2", "kp_ref", "kd_ref", "duration", "control_rate", "sim_dt"):
            args += [_option(name), repr(getattr(self, name))]
        if self.integrator != RunSpec.integrator:
            args += ["--integrator", self.integrator]
        for p in self.pushes:
            args += ["--push", *map(repr, (p.t, *p.force, p.duration))]
        for d in self.drags:
            args += ["--drag", *map(repr, (d.t, *d.offset, d.max_force, d.ramp, d.hold))]
        for name, option in (("payload_kg", "--payload"), ("joint_damping", "--joint-damping"),
                             ("joint_friction", "--joint-friction")):  # fmt: skip
            if getattr(self, name):
                args += [option, repr(getattr(self, name))]
        if self.torque_limits is not None:
            args += ["--torque-limits", self.torque_limits]
        if self.qp_torque_limits:
            args.append("--qp-torque-limits")
        return args

    def command(self) -> str:
        """`argv` as one shell command line."""
        return shlex.join(["passivity-cbf", *self.argv()])


def execute(spec: RunSpec, *, session: Session | None = None, on_tick: Callable[[Tick], None] | None = None,
            on_progress: Callable[[float, float], None] | None = None) -> dict:  # fmt: skip
    """Run `spec` (in `session` if given, else a fresh one) and return the run summary (DESIGN §7) with the
    spec's `run_key`."""
    from . import experiment

    session = spec.session() if session is None else session
    summary = experiment.run(session, spec.duration, on_tick=on_tick, on_progress=on_progress, pushes=spec.pushes,
                             drags=spec.drags)  # fmt: skip
    summary["run_key"] = spec.key()
    return summary


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def _vec3(value: Any, option: str) -> Vec3:
    try:
        out = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise SpecError(option, f"expects 3 numbers, got {value!r}") from None
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise SpecError(option, f"expects 3 finite numbers, got {value!r}")
    return out  # type: ignore[return-value]


MAX_DRAG_OFFSET_M = 2.0  # a scripted drag's target moves at most this far, m


def _drag(d: Drag, run_duration: float) -> Drag:
    t, offset = float(d.t), _vec3(d.offset, "--drag")
    max_force, ramp, hold = float(d.max_force), float(d.ramp), float(d.hold)
    if not (math.isfinite(t) and 0 <= t < run_duration):
        raise SpecError("--drag", f"start time must be in [0, {run_duration:g}) s (the run), got {d.t}")
    if not math.hypot(*offset) <= MAX_DRAG_OFFSET_M:
        raise SpecError("--drag", f"the target may move at most {MAX_DRAG_OFFSET_M:g} m, got {math.hypot(*offset):.4g} m")
    if not (math.isfinite(max_force) and 0 < max_force <= MAX_PUSH_FORCE):
        raise SpecError("--drag", f"the force cap must be in (0, {MAX_PUSH_FORCE:g}] N, got {d.max_force}")
    for name, value in (("ramp", ramp), ("hold", hold)):
        if not (math.isfinite(value) and 0 < value <= MAX_PUSH_DURATION):
            raise SpecError("--drag", f"{name} must be in (0, {MAX_PUSH_DURATION:g}] s, got {value}")
    return Drag(t, offset, max_force, ramp, hold)


def _push(p: Push, run_duration: float) -> Push:
    t, duration, force = float(p.t), float(p.duration), _vec3(p.force, "--push")
    if not (math.isfinite(t) and 0 <= t < run_duration):
        raise SpecError("--push", f"start time must be in [0, {run_duration:g}) s (the run), got {p.t}")
    try:  # the session's own limits: a finite force of at most MAX_PUSH_FORCE, a duration in (0, MAX_PUSH_DURATION]
        check_push(force, duration)
    except ValueError as err:
        raise SpecError("--push", str(err)) from None
    return Push(t, force, duration)
