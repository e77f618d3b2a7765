"""The MuJoCo world: load the scene, read and set the arm's state, apply torques, pushes and the mouse
spring, step, and report the external joint torques each plant step (for the passivity ledger).

The only module besides telemetry-free tests that imports mujoco. Joint order is mapped to the
controller's model by name (`joint_mapping`), never assumed. Plant options (model error, torque limits;
`plant.py`) change this model only, never the controller's. The integrator is the `Sim`'s choice, not the
MJCF's: MuJoCo's semi-implicit Euler (the default here and the page's) or its fourth-order Runge-Kutta (headless
runs' default, `RunSpec`), whose smaller error keeps the plant's own integration out of the passivity ledger
(docs/guarantees.md, "The undisturbed ledger").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from .drag import ActiveDrag, Spring, SpringWrench
from .plant import PlantConfigurator, PlantOptions

INTEGRATORS = ("euler", "rk4")  # MuJoCo's semi-implicit Euler (the MJCF's) or its fourth-order Runge-Kutta


@dataclass(frozen=True, slots=True)
class JointMapping:
    """Where the model's joints live in MuJoCo: qpos, qvel/dof and actuator indices, model order."""

    qpos: np.ndarray
    dof: np.ndarray
    actuator: np.ndarray


def joint_mapping(model: mujoco.MjModel, joint_names: list[str]) -> JointMapping:
    """Map joints named in the controller's order to MuJoCo indices; each must be a hinge driven by one
    motor with gear 1 (so ctrl is torque)."""
    qpos, dof, act = [], [], []
    for name in joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"MuJoCo model has no joint {name!r}")
        if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"joint {name!r} is not a hinge")
        drivers = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                   and model.actuator_trnid[a, 0] == jid]  # fmt: skip
        if len(drivers) != 1 or model.actuator_gear[drivers[0], 0] != 1.0:
            raise ValueError(f"joint {name!r} needs exactly one motor with gear 1")
        qpos.append(model.jnt_qposadr[jid])
        dof.append(model.jnt_dofadr[jid])
        act.append(drivers[0])
    return JointMapping(np.array(qpos), np.array(dof), np.array(act))


class ExternalStep(NamedTuple):
    """One plant step on which a force outside the controller's model acted (controller joint order).

    `tau` is every joint torque over the step that the controller's model lacks and MuJoCo names: the push
    (`xfrc_applied` mapped to the joints), the mouse spring (`qfrc_applied`), the constraint rows (`qfrc_constraint`:
    joint limits and dry friction) and joint damping (−D v⁺, the implicit step's). A payload's weight and inertia
    change the plant's own terms and are not in it."""

    v_before: np.ndarray  # (nv,) joint velocities at the step's start, rad/s
    v_after: np.ndarray  # (nv,) at its end
    tau: np.ndarray  # (nv,) N·m


class Sim:
    """The simulated plant. Time in s, torques N·m, forces N."""

    def __init__(self, joint_names: list[str], scene: Path, timestep: float | None = None,
                 tool_site: str = "tool", plant: PlantOptions | None = None,
                 integrator: str = "euler") -> None:  # fmt: skip
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        self.model = mujoco.MjModel.from_xml_path(str(scene))
        if timestep is not None:
            self.model.opt.timestep = timestep
        self.integrator = integrator
        self._rk4 = integrator == "rk4"
        self.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4 if self._rk4 else mujoco.mjtIntegrator.mjINT_EULER
        self.data = mujoco.MjData(self.model)
        self.timestep = float(self.model.opt.timestep)  # s; fixed from here on (a read of `opt` costs ~1.4 µs)
        if not _can_collide(self.model):  # then MuJoCo's collision pass finds nothing, at ~1 µs a step: skip it
            self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self._warnings = self.data.warning.number  # a live view of every warning's count (one read a tick)
        self.map = joint_mapping(self.model, joint_names)
        self._mjcf_damping = self.model.dof_damping.copy()
        self._M = np.zeros((self.model.nv, self.model.nv))  # the step's inertia, for RK4's implicit damping
        self._damping_force = np.zeros(self.model.nv)  # that damping over the last RK4 step, N·m
        self.plant_config = PlantConfigurator(self.model, self.map.dof, self.map.actuator, tool_site)
        self._limits = self.plant_config.torque_limits  # N·m, controller joint order
        self.moves = 0  # counts `reset` and `step` calls: a (q, v) read at one count holds until the next
        self.set_plant(plant or PlantOptions())
        self._drag: ActiveDrag | None = None
        self.drag_reading: SpringWrench | None = None  # the spring's last wrench (read by the render thread)
        self.external: list[ExternalStep] = []  # the last `step` call's plant steps with an external force
        self._site = self.model.site(tool_site).id
        self._tool_body = int(self.model.site_bodyid[self._site])
        self._push = np.zeros(3)
        self._pushing = False
        self.applied = np.zeros(len(joint_names))  # the torque the motors delivered on the last `step`, N·m
        # Views of the arm's entries when the joints are contiguous in MuJoCo (they are for this arm); MjData's
        # arrays never move, and a view made once saves the property access and the fancy indexing per tick.
        qpos, dof, act = _as_slice(self.map.qpos), _as_slice(self.map.dof), _as_slice(self.map.actuator)
        contiguous = all(isinstance(i, slice) for i in (qpos, dof, act))
        self._views = (self.data.qpos[qpos], self.data.qvel[dof], self.data.ctrl[act]) if contiguous else None

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def plant(self) -> PlantOptions:
        return self.plant_config.options

    def set_plant(self, options: PlantOptions) -> None:
        """Apply plant options to the model (call between steps, best with a `reset`)."""
        self.model.dof_damping[:] = self._mjcf_damping
        self.plant_config.apply(options, self.data)
        self._limited = options.torque_limits is not None
        self._friction = bool(self.model.dof_frictionloss.any())
        # Joint damping D (every dof), or None. RK4 takes damping explicitly, and a light wrist's mode (d λmax(M⁻¹),
        # λmax up to 3.5e3 1/(kg·m²) on the Gen3) leaves its stability region (|h λ| < 2.79) from d ≈ 0.8 N·m·s/rad
        # at 1 ms: every run diverged within 20 ms at the page's 2 N·m·s/rad. So RK4 steps leave damping out of the
        # model and hold the force of MuJoCo's implicit Euler step over each (`_implicit_damping`).
        self._damping = self.model.dof_damping.copy() if self.model.dof_damping.any() else None
        if self._rk4 and self._damping is not None:
            self.model.dof_damping[:] = 0.0

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Set the arm to (q, v) at t = 0 with no torque, no push and no drag."""
        self.moves += 1
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.map.qpos] = q
        self.data.qvel[self.map.dof] = 0.0 if v is None else v
        self._push[:] = 0.0
        self._pushing = False
        self.applied = np.zeros(self.map.dof.shape[0])
        self.set_drag(None)
        self.external = []
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) in the controller's joint order (copies)."""
        if self._views is not None:
            return self._views[0].copy(), self._views[1].copy()
        return self.data.qpos[self.map.qpos], self.data.qvel[self.map.dof]

    def set_torque(self, tau: np.ndarray) -> bool:
        """Command the motors; True if a torque limit clips τ (only with `torque_limits` on; MuJoCo's
        `forcerange` then does the clamping). `applied` is then the torque the motors deliver."""
        if self._views is not None:
            self._views[2][:] = tau
        else:
            self.data.ctrl[self.map.actuator] = tau
        clipped = self._limited and bool((np.abs(tau) > self._limits).any())
        self.applied = np.clip(tau, -self._limits, self._limits) if clipped else tau
        return clipped

    def set_drag(self, spring: Spring | None) -> None:
        """Start, move or (None) release the mouse spring; it acts from the next `step`."""
        if spring is None:
            if self._drag is not None:
                self.data.qfrc_applied[:] = 0.0
            self._drag, self.drag_reading = None, None
        elif self._drag is not None and self._drag.spring.grab_id == spring.grab_id:
            self._drag.retarget(spring)
        else:
            self._drag = ActiveDrag(self.model, spring)

    @property
    def drag(self) -> Spring | None:
        return self._drag.spring if self._drag is not None else None

    def set_push(self, force: np.ndarray) -> None:
        """A world-frame force (N) acting at the tool point until changed; zero to release."""
        self._push[:] = force
        self._pushing = bool(self._push.any())
        if not self._pushing:
            self.data.xfrc_applied[self._tool_body] = 0.0

    def step(self, n: int = 1) -> bool:
        """Advance n plant steps with the current torque, push and drag; True if a joint range was enforced.

        The arm's geoms do not collide, so MuJoCo's constraint rows are joint limits and, with
        `joint_friction`, dry-friction rows. Steps with a torque outside the controller's model are listed in
        `external` (every step with joint damping or friction on). The
        spring is computed at each step's own state (between `mj_step1` and `mj_step2`, which together are
        `mj_step` for the Euler integrator; `_rk4_step` for Runge-Kutta)."""
        m, d = self.model, self.data
        limited = False
        self.moves += 1
        self.external = []
        velocities = self._views[1] if self._views is not None else None
        for _ in range(n):
            # v at the step's start, needed only if an external force acts on it (known for the push and the
            # spring before the step, for the joint-limit rows after it).
            v_before = velocities.copy() if velocities is not None else d.qvel[self.map.dof]
            if self._pushing:
                self._apply_push()
            if self._rk4:
                limit_rows, tau_ext = self._rk4_step()
            else:
                if self._drag is not None:
                    mujoco.mj_step1(m, d)
                    self.drag_reading = self._drag.apply(m, d)
                    mujoco.mj_step2(m, d)
                else:
                    mujoco.mj_step(m, d)
                limit_rows, tau_ext = self._step_forces()
            limited = limited or limit_rows
            if self._damping is not None:  # the step's damping force, −D v⁺ (Euler: v⁺ its end velocity)
                damping = (self._damping_force if self._rk4 else -self._damping * d.qvel)[self.map.dof]
                tau_ext = damping if tau_ext is None else tau_ext + damping
            if tau_ext is not None:
                self.external.append(ExternalStep(v_before, d.qvel[self.map.dof], tau_ext))
        return limited

    def _rk4_step(self) -> tuple[bool, np.ndarray | None]:
        """One Runge-Kutta plant step, as `mj_step` takes it (`mj_step1`, the acceleration stage, `mj_checkAcc`,
        `mj_RungeKutta`), with the spring applied and the external torque read at the step's start, before the
        stages move `data` on; returns (joint-limit rows acted, the external torque or None). The stages see the
        same applied forces; the constraint rows' force is the start's (the stages' own are not kept), with joint
        damping the solve's with the damping's force among the applied ones (`step` adds that force to the torque)."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        if self._drag is not None:
            self.drag_reading = self._drag.apply(m, d)
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)
        mujoco.mj_checkAcc(m, d)
        if self._damping is None:
            forces = self._step_forces()
            mujoco.mj_RungeKutta(m, d, 4)
            return forces
        spring = d.qfrc_applied.copy()
        self._damping_force = self._implicit_damping()
        d.qfrc_applied += self._damping_force
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)  # the first stage, and the constraint rows, with it
        forces = self._step_forces(spring)
        mujoco.mj_RungeKutta(m, d, 4)
        d.qfrc_applied[:] = spring
        return forces

    def _implicit_damping(self) -> np.ndarray:
        """−D v⁺, the damping force of MuJoCo's implicit Euler step from the step's start, (M + hD)(v⁺ − v) =
        h (M q̈ − D v) with q̈ the undamped acceleration in `data`. Held over an RK4 step, it relaxes the damped modes
        as that step does (v⁺ = v + h (f − D v)/(m + hD) for a mode of inertia m: stable at any h, settling at f/D),
        while the rest of the dynamics keeps RK4's order."""
        m, d, h, D = self.model, self.data, self.timestep, self._damping
        mujoco.mj_fullM(m, d, self._M)
        dv = np.linalg.solve(self._M + h * np.diag(D), h * (self._M @ d.qacc - D * d.qvel))
        return -D * (d.qvel + dv)

    def _step_forces(self, spring: np.ndarray | None = None) -> tuple[bool, np.ndarray | None]:
        """With `data`'s constraint rows and kinematics those of the step's start: whether joint-limit rows act, and
        the step's external torque but its damping (None where nothing outside the model acts); `spring` is the
        spring's share of `qfrc_applied` when that holds more (RK4's damping force)."""
        constrained = self.data.nefc > 0
        limit_rows = constrained and (not self._friction or self._has_limit_rows())
        external = self._pushing or self._drag is not None or constrained
        return limit_rows, self._external_torque(constrained, spring) if external else None

    def _has_limit_rows(self) -> bool:
        return bool((self.data.efc_type[: self.data.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT).any())

    def _external_torque(self, constrained: bool, spring: np.ndarray | None) -> np.ndarray:
        """The external joint torque of the step just taken but its damping (MuJoCo dof order → controller order).

        Called where the kinematics in `data` are those of the step's start (after `mj_step` for Euler, before the
        stages for Runge-Kutta), where MuJoCo mapped `xfrc_applied` to the joints, so the same mapping is
        recomputed here with `mj_applyFT`."""
        m, d = self.model, self.data
        tau = np.zeros(m.nv)
        if self._drag is not None:
            tau += d.qfrc_applied if spring is None else spring
        if self._pushing:
            body = self._tool_body
            wrench = d.xfrc_applied[body]
            mujoco.mj_applyFT(m, d, wrench[:3].copy(), wrench[3:].copy(), d.xipos[body].copy(), body, tau)
        if constrained:
            tau += d.qfrc_constraint
        return tau[self.map.dof]

    def instability(self) -> str | None:
        """The name of MuJoCo's instability warning raised since the last reset (bad qpos, qvel or qacc: MuJoCo
        then silently resets the state to qpos0), or None."""
        w = self._warnings
        if not (w[_BADQACC] or w[_BADQVEL] or w[_BADQPOS]):  # the common case: three reads (0.5 µs; `any` 3.5 µs)
            return None
        for kind in _INSTABILITY:
            if self._warnings[kind] > 0:
                return kind.name.removeprefix("mjWARN_").lower()
        return None

    def tool_grab(self) -> tuple[int, np.ndarray, np.ndarray]:
        """A mouse-spring grab of the tool point: the last link's body id, the point in that body's frame and in
        the world (m)."""
        body, point = self._tool_body, self.tool_position()
        R = self.data.xmat[body].reshape(3, 3)
        return body, R.T @ (point - self.data.xpos[body]), point

    def tool_position(self) -> np.ndarray:
        return self.data.site_xpos[self._site].copy()

    def tool_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self._site].reshape(3, 3).copy()

    def _apply_push(self) -> None:
        # xfrc_applied is a wrench at the body's centre of mass: move the force from the tool point there.
        lever = self.data.site_xpos[self._site] - self.data.xipos[self._tool_body]
        self.data.xfrc_applied[self._tool_body, :3] = self._push
        self.data.xfrc_applied[self._tool_body, 3:] = np.cross(lever, self._push)


_INSTABILITY = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
_BADQACC, _BADQVEL, _BADQPOS = (int(kind) for kind in _INSTABILITY)


def _can_collide(model: mujoco.MjModel) -> bool:
    """Whether any contact can arise: explicit contact pairs, or a geom whose contype meets another's conaffinity."""
    if model.npair > 0:
        return True
    meets = np.bitwise_and.outer(model.geom_contype, model.geom_conaffinity) != 0
    np.fill_diagonal(meets, False)  # a geom never collides with itself
    return bool(meets.any())


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """`index` as a slice if it is a run of consecutive integers, else unchanged."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index
