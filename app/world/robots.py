"""A robot is data: one folder under `assets/` with its MJCF and a `robot.toml` that says what the MJCF cannot.

The MJCF is the one model MuJoCo and pinocchio both load: links, inertias, joint ranges (every joint with a
finite range gets barrier rows) and the motors' torque limits (each `<motor>`'s `forcerange`). `robot.toml`
adds the tool site, q₀, the recovery posture, the scenarios' goals and three figures for the page (the rated
payload, the largest μ and the largest push shown safe within the motors' torque limits). See
`assets/gen3/robot.toml` for the fields.

`load_robot("gen3")` reads `assets/gen3/`; `load_robot("path/to/folder")` (or the path of an MJCF file with
`robot.toml` beside it) reads a user's own arm. What the code cannot handle is refused with one line saying
what and where (`RobotError`): joints other than hinges, a missing tool site, a closed chain (equality
constraints), a joint without exactly one motor of gear 1.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

ASSETS = Path(__file__).resolve().parents[2] / "assets"
DEFAULT_ROBOT = "gen3"
SCENARIO_NAMES = ("paper", "reachable", "overhead")  # every robot defines these three (see `Scenario`)


class RobotError(ValueError):
    """A robot folder or its MJCF cannot be used; the message says what and where."""


@dataclass(frozen=True)
class Scenario:
    """An experiment's set-up for one robot: initial posture, goal pose and (optionally) the reference's start
    pose (world frame, m and rad). `reference_*` None means the reference starts at the tool pose at q0."""

    name: str
    description: str
    q0: np.ndarray
    goal_rpy: np.ndarray
    goal_position: np.ndarray
    reference_rpy: np.ndarray | None = None
    reference_position: np.ndarray | None = None
    robot: str = DEFAULT_ROBOT  # `load_robot`'s argument: a name under assets/ or a path


@dataclass(frozen=True)
class Robot:
    """One arm's description (`robot.toml`, read and checked against its MJCF)."""

    name: str  # what `--robot` was given: a folder name under assets/ or a path
    title: str
    mjcf: Path  # the model MuJoCo and pinocchio load
    scene: Path  # what the plant simulates (the MJCF itself unless a scene file wraps it)
    tool_site: str
    joint_names: tuple[str, ...]
    q0: np.ndarray
    recovery_posture: np.ndarray
    max_payload_kg: float
    largest_mu: float
    max_push_within_motors_n: float  # the page's push cap while the motors' limits are on (inf: the page's own cap)
    scenarios: dict[str, Scenario]


def robot_names() -> tuple[str, ...]:
    """The robots shipped under assets/: every folder with a robot.toml."""
    return tuple(sorted(p.parent.name for p in ASSETS.glob("*/robot.toml")))


@functools.lru_cache(maxsize=16)
def load_robot(name: str = DEFAULT_ROBOT) -> Robot:
    """The robot called `name` under assets/, or the one in the folder (or beside the MJCF file) `name` points
    to; RobotError, in one line, if it cannot be used."""
    folder, mjcf_file = _locate(name)
    toml_path = folder / "robot.toml"
    try:
        data = tomllib.loads(toml_path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise RobotError(f"{toml_path}: {err}") from None
    where = str(toml_path)
    mjcf = folder / _field(data, "mjcf", str, where) if mjcf_file is None else mjcf_file
    scene = folder / data["scene"] if "scene" in data else mjcf
    tool_site = _field(data, "tool_site", str, where)
    joint_names = check_mjcf(mjcf, tool_site)
    if scene != mjcf:
        check_mjcf(scene, tool_site)
    nv = len(joint_names)
    q0 = _vector(data, "q0", nv, where)
    recovery = _vector(data, "recovery_posture", nv, where) if "recovery_posture" in data else q0
    scenarios_data = data.get("scenarios", {})
    missing = [s for s in SCENARIO_NAMES if s not in scenarios_data]
    if missing:
        raise RobotError(f"{where}: no [scenarios.{missing[0]}] (every robot defines {', '.join(SCENARIO_NAMES)})")
    scenarios = {}
    for key in SCENARIO_NAMES:
        s, at = scenarios_data[key], f"{where} [scenarios.{key}]"
        has_reference = "reference_position" in s
        scenarios[key] = Scenario(
            name=key, description=_field(s, "description", str, at), q0=q0,
            goal_rpy=_vector(s, "goal_rpy", 3, at), goal_position=_vector(s, "goal_position", 3, at),
            reference_rpy=_vector(s, "reference_rpy", 3, at) if has_reference else None,
            reference_position=_vector(s, "reference_position", 3, at) if has_reference else None, robot=name,
        )  # fmt: skip
    return Robot(name=name, title=str(data.get("title", name)), mjcf=mjcf, scene=scene, tool_site=tool_site,
                 joint_names=joint_names, q0=q0, recovery_posture=recovery,
                 max_payload_kg=_positive(data, "max_payload_kg", 4.0, where),
                 largest_mu=_positive(data, "largest_mu", math.inf, where),
                 max_push_within_motors_n=_positive(data, "max_push_within_motors_n", math.inf, where),
                 scenarios=scenarios)  # fmt: skip


def get_scenario(name: str, robot: str = DEFAULT_ROBOT) -> Scenario:
    """The scenario called `name` of `robot`, or KeyError listing the known ones."""
    if name not in SCENARIO_NAMES:
        raise KeyError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIO_NAMES)}")
    return load_robot(robot).scenarios[name]


def check_mjcf(path: Path, tool_site: str) -> tuple[str, ...]:
    """The MJCF's joint names in order, after checking that the code can drive it: RobotError otherwise."""
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise RobotError(f"{path}: MuJoCo cannot load it: {str(err).splitlines()[0]}") from None
    names = []
    for j in range(model.njnt):
        joint = model.joint(j)
        kind = mujoco.mjtJoint(model.jnt_type[j]).name.removeprefix("mjJNT_").lower()
        if kind != "hinge":
            raise RobotError(f"{path}: joint {joint.name or j!r} is a {kind} joint; only hinge joints are supported")
        drivers = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                   and model.actuator_trnid[a, 0] == j]  # fmt: skip
        if len(drivers) != 1:
            raise RobotError(f"{path}: joint {joint.name!r} has {len(drivers)} actuators; it needs exactly one motor")
        if model.actuator_gear[drivers[0], 0] != 1.0 or model.actuator_gaintype[drivers[0]] != 0:
            raise RobotError(f"{path}: the actuator of joint {joint.name!r} is not a motor of gear 1 (ctrl = torque)")
        names.append(joint.name)
    if not names:
        raise RobotError(f"{path}: no joints")
    if model.nu != len(names):
        raise RobotError(f"{path}: {model.nu} actuators for {len(names)} joints; each joint needs exactly one motor")
    if model.neq > 0:
        raise RobotError(f"{path}: {model.neq} equality constraint(s), a closed chain; only open chains are supported")
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tool_site) < 0:
        raise RobotError(f"{path}: no site named {tool_site!r} (the tool; set tool_site in robot.toml)")
    return tuple(names)


def _locate(name: str) -> tuple[Path, Path | None]:
    """The robot's folder and, when `name` is an MJCF file, that file."""
    if name in robot_names():
        return ASSETS / name, None
    path = Path(name).expanduser()
    if path.is_dir():
        if not (path / "robot.toml").is_file():
            raise RobotError(f"{path}: no robot.toml in this folder (see assets/gen3/robot.toml)")
        return path, None
    if path.is_file() and path.suffix == ".xml":
        if not (path.parent / "robot.toml").is_file():
            raise RobotError(f"{path}: no robot.toml beside this MJCF (see assets/gen3/robot.toml)")
        return path.parent, path
    raise RobotError(f"unknown robot {name!r}: choose one of {', '.join(robot_names())}, or give a folder with a "
                     "robot.toml")  # fmt: skip


def _field(data: dict, key: str, kind: type, where: str):  # noqa: ANN202
    if key not in data:
        raise RobotError(f"{where}: no {key}")
    if not isinstance(data[key], kind):
        raise RobotError(f"{where}: {key} must be a {kind.__name__}, got {data[key]!r}")
    return data[key]


def _vector(data: dict, key: str, n: int, where: str) -> np.ndarray:
    value = _field(data, key, list, where)
    if len(value) != n or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in value):
        raise RobotError(f"{where}: {key} must be {n} finite numbers, got {value!r}")
    return np.array(value, dtype=float)


def _positive(data: dict, key: str, default: float, where: str) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise RobotError(f"{where}: {key} must be a positive number, got {value!r}")
    return float(value)
