"""Plant options: model error and torque limits applied to the simulated arm only.

The controller's pinocchio model is built from the MJCF and never sees these; only the MuJoCo model the
`Sim` steps is changed, so each option takes away one of the paper's idealisations:

- `payload_kg`: a point mass at the tool site, merged into the tool's body (mass, centre of mass and
  inertia by the parallel-axis theorem), as if the arm carried an object the controller does not know.
- `joint_damping` (N·m·s/rad) and `joint_friction` (N·m, MuJoCo's dry `frictionloss`) on every arm joint.
- `torque_limits="motors"` (or the robot's name, e.g. "gen3"): the motors saturate at the actuators' torque
  limits (the `forcerange` of each `<motor>` in the robot's MJCF, stored there but not enforced unless this
  option is on). A robot's name names its own limits only (`Session` refuses "panda" on the Gen3).

With the defaults the model is exactly the MJCF's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from .robots import robot_names

TORQUE_LIMIT_SETS = ("motors", *robot_names())
MAX_PAYLOAD_KG = 10.0  # beyond any plausible load of these arms (the Gen3 and the Panda are rated 4 and 3 kg)


class PlantError(ValueError):
    """An invalid plant option; `field` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, slots=True)
class PlantOptions:
    """What the simulated plant has that the controller's model does not. Defaults: nothing."""

    payload_kg: float = 0.0  # point mass at the tool site, kg
    joint_damping: float = 0.0  # viscous damping on every joint, N·m·s/rad
    joint_friction: float = 0.0  # dry friction (MuJoCo frictionloss) on every joint, N·m
    torque_limits: str | None = None  # None (unlimited, the paper's Assumption 1), "motors" or a robot's name

    def __post_init__(self) -> None:
        for name, high in (("payload_kg", MAX_PAYLOAD_KG), ("joint_damping", math.inf), ("joint_friction", math.inf)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= high):
                raise PlantError(name, f"must be a finite number in [0, {high:g}], got {value!r}")
        if self.torque_limits is not None and self.torque_limits not in TORQUE_LIMIT_SETS:
            raise PlantError("torque_limits", f"must be one of {TORQUE_LIMIT_SETS} or None, got {self.torque_limits!r}")

    @property
    def ideal(self) -> bool:
        """True when the plant is exactly the controller's model."""
        return self == PlantOptions()

    def as_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """One line for the status panel."""
        limits = self.torque_limits or "off"
        return (f"payload {self.payload_kg:g} kg, damping {self.joint_damping:g} N·m·s/rad, "
                f"friction {self.joint_friction:g} N·m, torque limits {limits}")  # fmt: skip


@dataclass(frozen=True, slots=True)
class _Pristine:
    """The MuJoCo model's values that plant options change, as loaded from the MJCF."""

    body: int
    mass: float
    ipos: np.ndarray
    iquat: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    frictionloss: np.ndarray
    forcelimited: np.ndarray


class PlantConfigurator:
    """Applies `PlantOptions` to one MuJoCo model in place, always starting from the MJCF's values, so
    options can be changed (at a reset) any number of times."""

    def __init__(self, model: mujoco.MjModel, dofs: np.ndarray, actuators: np.ndarray, tool_site: str = "tool") -> None:
        self.model, self.dofs, self.actuators = model, np.asarray(dofs), np.asarray(actuators)
        site = model.site(tool_site).id
        body = int(model.site_bodyid[site])
        self.site_pos = model.site_pos[site].copy()  # tool site in its body's frame
        self._pristine = _Pristine(
            body=body, mass=float(model.body_mass[body]), ipos=model.body_ipos[body].copy(),
            iquat=model.body_iquat[body].copy(), inertia=model.body_inertia[body].copy(),
            damping=model.dof_damping[self.dofs].copy(), frictionloss=model.dof_frictionloss[self.dofs].copy(),
            forcelimited=model.actuator_forcelimited[self.actuators].copy(),
        )  # fmt: skip
        self.options = PlantOptions()

    @property
    def torque_limits(self) -> np.ndarray:
        """The motors' torque limits from the MJCF (N·m, the upper end of each `forcerange`), actuator order."""
        return self.model.actuator_forcerange[self.actuators, 1].copy()

    def apply(self, options: PlantOptions, data: mujoco.MjData) -> None:
        """Set the model to the MJCF plus `options`; recomputes MuJoCo's derived constants (`mj_setConst`)."""
        m, p = self.model, self._pristine
        mass, com, quat, inertia = merge_point_mass(p.mass, p.ipos, p.iquat, p.inertia, options.payload_kg,
                                                    self.site_pos)  # fmt: skip
        m.body_mass[p.body], m.body_ipos[p.body], m.body_iquat[p.body], m.body_inertia[p.body] = mass, com, quat, inertia
        m.dof_damping[self.dofs] = p.damping + options.joint_damping
        m.dof_frictionloss[self.dofs] = p.frictionloss + options.joint_friction
        m.actuator_forcelimited[self.actuators] = p.forcelimited if options.torque_limits is None else 1
        if options.payload_kg != self.options.payload_kg:
            mujoco.mj_setConst(m, data)  # subtree masses, invweight0 (the drag spring's mass) and friends
        self.options = options


def merge_point_mass(mass: float, com: np.ndarray, iquat: np.ndarray, inertia: np.ndarray, point_mass: float,
                     point: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """A body (mass, centre of mass, principal-axes quaternion, principal moments; body frame) with a point
    mass added at `point`: the combined mass, centre of mass and principal inertia about it.

    Parallel-axis theorem: I' = Σ_k [R_k I_k R_kᵀ + m_k (|d_k|² 1 − d_k d_kᵀ)], d_k = c_k − c'. With no
    point mass the inputs come back unchanged (bit for bit)."""
    com, iquat, inertia, point = (np.asarray(a, dtype=float) for a in (com, iquat, inertia, point))
    if point_mass == 0.0:
        return mass, com.copy(), iquat.copy(), inertia.copy()
    total = mass + point_mass
    new_com = (mass * com + point_mass * point) / total
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, iquat)
    R = R.reshape(3, 3)
    about_new = R @ np.diag(inertia) @ R.T + _shift(mass, com - new_com) + _shift(point_mass, point - new_com)
    moments, axes = np.linalg.eigh(about_new)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).reshape(9))
    return total, new_com, quat, moments


def _shift(mass: float, d: np.ndarray) -> np.ndarray:
    """Inertia of a point mass at offset d about the origin: m (|d|² 1 − d dᵀ)."""
    return mass * (d.dot(d) * np.eye(3) - np.outer(d, d))
