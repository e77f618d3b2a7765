"""The runs a sweep's options describe: goal sets, the product of the axes, one `Task` per run.

An axis is a name and its values; a task carries its `RunSpec` and the axis values that produced it
(`axes`), which become the row's `axis.*` columns and the report's groups. Adding an axis is its list in the
`axes` dict the command builds and its entry in `SPEC_FIELDS` (or its own disturbance builder below).

Disturbances are drawn per run: a push's and a drag's directions are uniform on the sphere, seeded by `--seed`,
the goal and every axis value but the controller, so the four controllers meet the same disturbance on the
same goal while every other cell of the sweep gets a fresh one.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..experiment import Drag, Push
from ..runspec import RunSpec

SHELL_CENTRE = np.array([0.0, 0.0, 0.3])  # m: about the shoulder, so the shell measures reach
MIN_GOAL_Z = 0.05  # m above the floor
GRID_RPY = (math.pi, 0.0, math.pi / 2)  # tool pointing down, as the paper's goal
PUSH_DURATION = 0.2  # s, as `run --push`
PUSH_AT = 0.25  # fraction of the run's duration at which a sweep's push or drag starts
DRAG_OFFSET_M = 0.3  # a sweep's drag moves the spring's target this far (over Drag.ramp, then holds it)
# axis name -> RunSpec field it sets (the disturbance axes push and drag build their own specs)
SPEC_FIELDS = {"robot": "robot", "controller": "controller", "epsilon": "epsilon", "control_rate": "control_rate", "w1": "w1", "w2": "w2",
               "kp_ref": "kp_ref", "kd_ref": "kd_ref", "payload": "payload_kg", "joint_damping": "joint_damping",
               "joint_friction": "joint_friction"}  # fmt: skip
# axes added after sweeps were published: at 0 they stay out of the direction's seed, so those sweeps keep theirs
LATER_AXES = ("joint_damping", "joint_friction")


@dataclass(frozen=True)
class GoalPose:
    position: tuple[float, float, float]  # m, base frame
    rpy: tuple[float, float, float]  # rad


@dataclass(frozen=True)
class Task:
    """One run of a sweep: its spec and the axis values that made it (goal index, controller, ...)."""

    spec: RunSpec
    axes: dict[str, Any] = field(hash=False)

    @property
    def key(self) -> str:
        return self.spec.key()


class GoalsError(ValueError):
    """A `--goals` value that cannot be read."""


def random_goals(n: int, r_min: float, r_max: float, seed: int) -> list[GoalPose]:
    """n positions uniform in volume in the shell r_min ≤ |p − centre| ≤ r_max with z ≥ MIN_GOAL_Z
    (rejection sampling), orientation rpy (π, 0, yaw) with yaw uniform in [−π, π)."""
    rng = np.random.default_rng(seed)
    goals: list[GoalPose] = []
    while len(goals) < n:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        radius = (r_min**3 + rng.uniform() * (r_max**3 - r_min**3)) ** (1 / 3)
        p = SHELL_CENTRE + radius * direction
        yaw = rng.uniform(-math.pi, math.pi)
        if p[2] >= MIN_GOAL_Z:
            goals.append(GoalPose(tuple(float(x) for x in p), (math.pi, 0.0, float(yaw))))  # type: ignore[arg-type]
    return goals


def grid_goals(n: int, r_min: float, r_max: float) -> list[GoalPose]:
    """An n × n × n lattice over the shell's bounding box, keeping the points in the shell with
    z ≥ MIN_GOAL_Z, all with orientation GRID_RPY."""
    axis = np.linspace(-r_max, r_max, n) if n > 1 else np.zeros(1)
    goals = []
    for offset in itertools.product(axis, axis, axis):
        p = SHELL_CENTRE + np.array(offset)
        if r_min <= np.linalg.norm(offset) <= r_max and p[2] >= MIN_GOAL_Z:
            goals.append(GoalPose(tuple(float(round(x, 12)) for x in p), GRID_RPY))  # type: ignore[arg-type]
    return goals


def file_goals(path: Path) -> list[GoalPose]:
    """Goals from a CSV file, one `x y z r p y` per row (commas or whitespace; `#` comments and a header
    line allowed)."""
    try:
        text = path.read_text()
    except OSError as err:
        raise GoalsError(f"cannot read {path}: {err.strerror or err}") from None
    goals = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = next(csv.reader([line])) if "," in line else line.split()
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not goals and number == 1:  # a header
                continue
            raise GoalsError(f"{path}:{number}: not six numbers: {line!r}") from None
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            raise GoalsError(f"{path}:{number}: expected six finite numbers x y z r p y, got {line!r}")
        goals.append(GoalPose(tuple(values[:3]), tuple(values[3:])))  # type: ignore[arg-type]
    if not goals:
        raise GoalsError(f"{path} has no goals")
    return goals


def parse_goals(text: str, shell: tuple[float, float], seed: int) -> list[GoalPose]:
    """`random:N`, `grid:N` or a CSV file name."""
    kind, _, count = text.partition(":")
    if kind in ("random", "grid") and count:
        try:
            n = int(count)
        except ValueError:
            raise GoalsError(f"expected {kind}:N with N an integer, got {text!r}") from None
        if n < 1:
            raise GoalsError(f"N must be at least 1, got {n}")
        goals = random_goals(n, *shell, seed) if kind == "random" else grid_goals(n, *shell)
        if not goals:
            raise GoalsError(f"{text} leaves no goal in the shell")
        return goals
    return file_goals(Path(text))


def disturbance_direction(seed: int, goal_index: int, axes: dict[str, Any], stream: int) -> np.ndarray:
    """A unit vector uniform on the sphere, fixed by the seed, the goal and the axis values other than the
    controller and the robot (so every controller and every arm gets the same one); `stream` tells the push's from
    the drag's."""
    cell = {k: v for k, v in axes.items() if k not in ("controller", "robot") and (k not in LATER_AXES or v != 0)}
    digest = hashlib.sha256(json.dumps(cell, sort_keys=True).encode()).digest()
    direction = np.random.default_rng([seed, goal_index, int.from_bytes(digest[:8], "little"), stream]).normal(size=3)
    return direction / np.linalg.norm(direction)


def build_tasks(base: RunSpec, goals: list[GoalPose], axes: dict[str, list], seed: int) -> list[Task]:
    """One task per element of goals × the product of the axes (in that nesting, so a partial sweep covers the
    controllers evenly), duplicates (same key) dropped."""
    tasks, seen = [], set()
    for g, goal in enumerate(goals):
        for values in itertools.product(*axes.values()):
            a = dict(zip(axes, values))
            fields = {SPEC_FIELDS[k]: v for k, v in a.items() if k in SPEC_FIELDS}
            spec = replace(base, goal_position=goal.position, goal_rpy=goal.rpy, **fields,
                           pushes=_pushes(a.get("push", 0.0), base.duration, seed, g, a),
                           drags=_drags(a.get("drag", 0.0), base.duration, seed, g, a))  # fmt: skip
            task = Task(spec, {"goal": g, **a})
            if task.key not in seen:
                seen.add(task.key)
                tasks.append(task)
    return tasks


def _pushes(magnitude: float, duration: float, seed: int, goal_index: int, axes: dict) -> tuple[Push, ...]:
    if magnitude == 0:
        return ()
    force = magnitude * disturbance_direction(seed, goal_index, axes, 0)
    return (Push(PUSH_AT * duration, tuple(float(f) for f in force), PUSH_DURATION),)  # type: ignore[arg-type]


def _drags(max_force: float, duration: float, seed: int, goal_index: int, axes: dict) -> tuple[Drag, ...]:
    if max_force == 0:
        return ()
    offset = DRAG_OFFSET_M * disturbance_direction(seed, goal_index, axes, 1)
    return (Drag(PUSH_AT * duration, tuple(float(x) for x in offset), float(max_force)),)  # type: ignore[arg-type]
