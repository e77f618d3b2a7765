"""The controller's model of the arm: pinocchio built from the MJCF, one `Terms` snapshot per tick.

Everything a controller needs at (q, v) is computed once in `RobotModel.terms` and handed over as one
record, so the controllers never call pinocchio themselves. Three pinocchio calls fill one `pin.Data`
(M, g, C with the joints' world Jacobians and their rate and placements); one compiled kernel
(`_task_space`) derives the rest: the tool's placement, its Jacobian, its rate and its kinematic Hessian and that
Hessian's rate (from the joints' motion subspaces), the task-space inertia, and the manipulability with
its gradient and the gradient's rate. At 7 joints numpy's and pinocchio's per-call overhead (~0.5–2 µs a
call) would dominate arithmetic this small.

Conventions: J is the 6×nv Jacobian of the tool frame in LOCAL_WORLD_ALIGNED, rows [linear; angular];
twists ξ = J v are world-aligned and taken at the tool point.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from .jit import kernel
from .linalg import a_bt, cho_solve, cholesky, mat_mat, mat_vec, spd_inverse, symmetric_from_upper

_LWA = pin.LOCAL_WORLD_ALIGNED
_SCALARS = ("mu", "mu_dot", "Jdot_mu_v", "singular", "kinetic_energy", "max_speed")
# J M⁻¹ Jᵀ counts as singular when its smallest pivot is at most this fraction of its largest diagonal entry.
# Along the paper's trajectory under the barrier (μ ≥ 0.03) the ratio of its extreme eigenvalues stays above
# ~1e-5; at q = 0 it is ~1e-16, where a plain Cholesky still succeeds and gives Λ ≈ 1e13 from round-off.
SINGULAR_RCOND = 1e-9  # the scalar fields of Terms, first in its buffer


class TermsLayout:
    """Where each field of `Terms` lives in its flat float64 buffer, for an arm with nv joints.

    `dtype` is the same layout as a record type: compiled kernels view the buffer as one record
    (`packed.view(dtype)[0]`) and read its fields by name. A flat buffer rather than a numpy record array,
    because numpy allocates record arrays field by field (~2 µs at 23 fields, against 0.2 µs).
    """

    def __init__(self, nv: int) -> None:
        self.dtype = _record_dtype(nv)
        self.size = self.dtype.itemsize // 8
        self.slices = {name: (offset // 8, offset // 8 + max(1, math.prod(sub.shape)), sub.shape)
                       for name, (sub, offset) in self.dtype.fields.items()}  # fmt: skip


@functools.cache
def _record_dtype(n: int) -> np.dtype:
    """`TermsLayout.dtype` for n joints, one object per n: numba's dispatcher looks a dtype argument up by
    equality, and a second, equal dtype object costs a field-by-field comparison (~0.5 µs) on every call."""
    return np.dtype([(name, float) for name in _SCALARS] + [
        ("q", float, n), ("v", float, n), ("M", float, (n, n)), ("C", float, (n, n)), ("g", float, n),
        ("nle", float, n), ("J", float, (6, n)), ("Jdot", float, (6, n)), ("Jdot_v", float, 6),
        ("R", float, (3, 3)), ("p", float, 3), ("xi", float, 6), ("J_mu", float, n), ("Jdot_mu", float, n),
        ("Minv", float, (n, n)), ("Lambda", float, (6, 6)), ("Lambda_inv", float, (6, 6)), ("Jbar", float, (n, 6)),
        ("Q", float, (6, n)), ("N_Minv", float, (n, n)),
    ])  # fmt: skip


class _Field:
    """A `Terms` attribute: a view of its slice of the buffer, made on first access and then cached."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, terms: Terms, owner: type | None = None) -> np.ndarray:
        start, stop, shape = terms.layout.slices[self.name]
        value = terms.__dict__[self.name] = terms.packed[start:stop].reshape(shape)
        return value


class _Scalar:
    """A scalar `Terms` attribute, as a Python float. The scalars lead the layout, so their offsets do not
    depend on nv; read on every access, which is cheaper than caching."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.index = _SCALARS.index(name)

    def __get__(self, terms: Terms, owner: type | None = None) -> float:
        return terms.packed.item(self.index)


class _Flag(_Scalar):
    """A boolean `Terms` attribute, stored as 0.0 or 1.0."""

    def __get__(self, terms: Terms, owner: type | None = None) -> bool:
        return terms.packed.item(self.index) != 0.0


class Terms:
    """Model quantities at one state (q, v). Shapes: nv = 7 joints, 6 task coordinates.

    All of it lives in one flat buffer, `packed` (laid out by `layout`); the attributes are views of it.
    Compiled kernels take `packed` whole, one argument instead of twenty, and the attributes cannot
    disagree with what the kernels read. Treat it as immutable; to change a field, change a copy
    (`Terms(t.packed.copy(), t.layout)`) before reading it.
    """

    q = _Field()  # (nv,) joint positions, rad
    v = _Field()  # (nv,) joint velocities, rad/s
    M = _Field()  # (nv, nv) joint-space inertia
    C = _Field()  # (nv, nv) Christoffel-consistent Coriolis matrix (Ṁ − 2C skew)
    g = _Field()  # (nv,) gravity torque
    nle = _Field()  # (nv,) C v + g
    J = _Field()  # (6, nv) tool Jacobian, world-aligned, [linear; angular]
    Jdot = _Field()  # (6, nv) time derivative of J along v
    Jdot_v = _Field()  # (6,) J̇ v
    R = _Field()  # (3, 3) tool orientation in the world
    p = _Field()  # (3,) tool position in the world, m
    xi = _Field()  # (6,) tool twist J v
    mu = _Scalar()  # manipulability sqrt(det(J Jᵀ))
    J_mu = _Field()  # (nv,) ∂μ/∂q
    Jdot_mu = _Field()  # (nv,) d/dt ∂μ/∂q along v
    mu_dot = _Scalar()  # μ̇ = J_μ v
    Jdot_mu_v = _Scalar()  # J̇_μ v
    Minv = _Field()  # (nv, nv) M⁻¹
    Lambda = _Field()  # (6, 6) task-space inertia (J M⁻¹ Jᵀ)⁻¹; its pseudo-inverse when `singular`
    Lambda_inv = _Field()  # (6, 6) J M⁻¹ Jᵀ
    Jbar = _Field()  # (nv, 6) dynamically consistent inverse M⁻¹ Jᵀ Λ
    Q = _Field()  # (6, nv) J M⁻¹ C − J̇
    N_Minv = _Field()  # (nv, nv) N_a M⁻¹ = M⁻¹ − J̄ J M⁻¹ (symmetric): the self-motion's acceleration per unit torque
    singular = _Flag()  # J M⁻¹ Jᵀ is numerically singular (pivot ≤ SINGULAR_RCOND of its scale): Λ, J̄, Q from its
    # rank-aware pseudo-inverse
    kinetic_energy = _Scalar()  # ½ vᵀ M v, J: all of the arm's motion, task and null space
    max_speed = _Scalar()  # max_i |v_i|, rad/s

    def __init__(self, packed: np.ndarray, layout: TermsLayout) -> None:
        self.packed = packed
        self.layout = layout

    def __repr__(self) -> str:
        return f"Terms(mu={self.mu:.4g}, p={np.round(self.p, 4).tolist()}, speed={np.linalg.norm(self.v):.4g})"


class ModelError(ValueError):
    """The MJCF cannot be used as the controller's model."""


class NonFiniteState(ValueError):
    """`RobotModel.terms` was given a non-finite q or v (a run that has already blown up)."""


class RobotModel:
    """Rigid-body model of a fixed-base, hinge-only arm with a named task frame."""

    def __init__(self, model: pin.Model, tool_frame: str = "tool") -> None:
        if model.nq != model.nv or any(joint.nv != 1 for joint in model.joints[1:]):
            # The kernel's Hessian formula (motion cross products of joint axes) assumes one-dof joints.
            raise ModelError(f"only one-dof joints with nq = nv are supported (nq={model.nq}, nv={model.nv})")
        if not model.existFrame(tool_frame):
            raise ModelError(f"the model has no frame named {tool_frame!r}")
        self.model = model
        self.nv = model.nv
        self.tool_frame = tool_frame
        self._fid = model.getFrameId(tool_frame)
        self._data = model.createData()  # the tick's pass
        self._data_query = model.createData()  # tool_pose and manipulability, kept apart from the tick
        self.layout = TermsLayout(self.nv)
        frame = model.frames[self._fid]
        chain = _chain_masks(model, frame.parentJoint)
        d, joint = self._data, self._data.oMi[frame.parentJoint]
        # The kernel's inputs besides (q, v): views of the Data members it reads (pinocchio updates them in
        # place, so no getter per tick), the tool frame's fixed placement on its joint, and the chain masks.
        self._kernel_inputs = (d.M, d.C, d.g, d.J, d.dJ, joint.rotation, joint.translation,
                               frame.placement.rotation.copy(), frame.placement.translation.copy(), *chain)  # fmt: skip
        self._tool_joint, self._tool_inertia = frame.parentJoint, pin.Inertia(model.inertias[frame.parentJoint])
        self.payload = 0.0  # kg carried at the tool frame's origin beyond the MJCF (`set_payload`)

    def set_payload(self, mass: float) -> None:
        """Carry a point mass (kg) at the tool frame's origin on top of the MJCF's tool body (0: the MJCF alone): the
        payload the controllers' model has learnt (payload.py). Every later `terms` includes it."""
        placement = self.model.frames[self._fid].placement
        point = pin.Inertia(float(mass), placement.translation, np.zeros((3, 3)))
        self.model.inertias[self._tool_joint] = self._tool_inertia + point
        self.payload = float(mass)

    @classmethod
    def from_mjcf(cls, path: str | Path, tool_frame: str = "tool") -> RobotModel:
        """Build the model from an MJCF file (the same file MuJoCo simulates)."""
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"no MJCF file at {path}")
        return cls(pin.buildModelFromMJCF(str(path)), tool_frame)

    @property
    def joint_names(self) -> list[str]:
        """Joint names in the order of q (the universe joint excluded)."""
        return list(self.model.names)[1:]

    def terms(self, q: np.ndarray, v: np.ndarray) -> Terms:
        """All model quantities at (q, v), computed once."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        self.pinocchio_pass(q, v)  # NaN in, NaN out: the kernel checks q and v
        layout = self.layout
        packed = np.empty(layout.size)
        if not _task_space(packed, layout.dtype, q, v, *self._kernel_inputs):
            raise NonFiniteState(f"non-finite state q={q}, v={v}")
        return Terms(packed, layout)

    def pinocchio_pass(self, q: np.ndarray, v: np.ndarray) -> None:
        """Every pinocchio call one tick needs (the benchmark's floor times exactly this).

        Fills the tick's Data: M's upper triangle (crba), g, then C with the joints' world Jacobians J and
        their rate dJ (computeCoriolisMatrix, which also places the joints). The kernel derives everything else
        from these: the tool's placement from its joint's (pinocchio's updateFramePlacement, the same products),
        the tool's kinematic Hessian and its rate.
        """
        m, d = self.model, self._data
        pin.crba(m, d, q)
        pin.computeGeneralizedGravity(m, d, q)
        pin.computeCoriolisMatrix(m, d, q, v)

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        """Tool pose at q (forward kinematics only)."""
        pin.framesForwardKinematics(self.model, self._data_query, np.asarray(q, dtype=float))
        return pin.SE3(self._data_query.oMf[self._fid])

    def manipulability(self, q: np.ndarray) -> float:
        """μ(q) = sqrt(det(J Jᵀ)) of the tool Jacobian."""
        d = self._data_query
        pin.computeJointJacobians(self.model, d, np.asarray(q, dtype=float))
        J = pin.getFrameJacobian(self.model, d, self._fid, _LWA)
        return _mu(J)


def _chain_masks(model: pin.Model, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """For the frame on `joint`: which velocity columns move it, (nv,), and ancestor[k, i], whether joint
    column k is a strict ancestor of column i, (nv, nv) (then moving q_k moves joint i's axis). As floats, 0/1."""
    col = {j: model.joints[j].idx_v for j in range(1, model.njoints)}
    in_chain = np.zeros(model.nv)
    ancestor = np.zeros((model.nv, model.nv))
    for j in model.supports[joint][1:]:
        in_chain[col[j]] = 1.0
    for i in range(1, model.njoints):
        for k in model.supports[i][1:-1]:
            ancestor[col[k], col[i]] = 1.0
    return in_chain, ancestor


def _mu(J: np.ndarray) -> float:
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


@kernel
def _cross(a: tuple, b: tuple) -> tuple:
    """a × b of 3-vectors held as tuples (registers, not arrays: nothing is allocated)."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@kernel
def _add(*vectors: tuple) -> tuple:
    """The sum of 3-vectors held as tuples."""
    x = y = z = 0.0
    for u in vectors:
        x, y, z = x + u[0], y + u[1], z + u[2]
    return x, y, z


@kernel
def _at(vec: np.ndarray, kind: int, i: int) -> tuple:
    """vec[kind, i] as a tuple of 3 (registers)."""
    return vec[kind, i, 0], vec[kind, i, 1], vec[kind, i, 2]


@kernel
def _tool_derivatives(S, dS, p, v, in_chain, ancestor):  # noqa: ANN001, ANN202
    """The tool's J, J̇ (6, n), and its kinematic Hessian and that Hessian's rate, H[i, k] = ∂J[:, i]/∂q_k and Ḣ
    (n, n, 6), world-aligned at the tool point p, from the joints' motion subspaces S (pinocchio's data.J:
    world frame, at the world origin) and their rate Ṡ (data.dJ).

    For 1-dof joints ∂S_i/∂q_k = S_k ×ₘ S_i when joint k is a strict ancestor of joint i and 0 otherwise, with
    the motion cross product (v_k, ω_k) ×ₘ (v_i, ω_i) = (ω_k × v_i + v_k × ω_i, ω_k × ω_i); so Ḣ needs no third
    derivative: d/dt (S_k ×ₘ S_i) = Ṡ_k ×ₘ S_i + S_k ×ₘ Ṡ_i. At the point, J_lin,i = v_i + ω_i × p, and every
    derivative of it picks up the terms of the moving p (∂p/∂q_k = J_lin,k, ṗ = J_lin v).
    """
    n = S.shape[1]
    P = (p[0], p[1], p[2])
    # Per joint column, as 3-vectors (rows of one array: typed lists would cost a few allocations each): the
    # motion subspace's linear and angular parts and their rates (zero off the tool's chain), then J_lin and J̇_lin.
    vec = np.zeros((6, n, 3))
    LIN, ANG, DLIN, DANG, JLIN, JDOT = 0, 1, 2, 3, 4, 5
    for i in range(n):
        if in_chain[i] > 0.0:
            for a in range(3):
                vec[LIN, i, a], vec[ANG, i, a] = S[a, i], S[3 + a, i]
                vec[DLIN, i, a], vec[DANG, i, a] = dS[a, i], dS[3 + a, i]
        j_lin = _add(_at(vec, LIN, i), _cross(_at(vec, ANG, i), P))
        for a in range(3):
            vec[JLIN, i, a] = j_lin[a]
    P_dot = (0.0, 0.0, 0.0)  # ṗ = J_lin v
    for i in range(n):
        P_dot = _add(P_dot, (vec[JLIN, i, 0] * v[i], vec[JLIN, i, 1] * v[i], vec[JLIN, i, 2] * v[i]))
    for i in range(n):
        jdot_lin = _add(_at(vec, DLIN, i), _cross(_at(vec, DANG, i), P), _cross(_at(vec, ANG, i), P_dot))
        for a in range(3):
            vec[JDOT, i, a] = jdot_lin[a]
    J, Jdot = np.zeros((6, n)), np.zeros((6, n))
    H, H_dot = np.zeros((n, n, 6)), np.zeros((n, n, 6))
    for i in range(n):
        for a in range(3):
            J[a, i], J[3 + a, i] = vec[JLIN, i, a], vec[ANG, i, a]
            Jdot[a, i], Jdot[3 + a, i] = vec[JDOT, i, a], vec[DANG, i, a]
        if in_chain[i] == 0.0:
            continue
        lin_i, ang_i, dlin_i, dang_i = _at(vec, LIN, i), _at(vec, ANG, i), _at(vec, DLIN, i), _at(vec, DANG, i)
        for k in range(n):
            J_lin_k, Jdot_lin_k = _at(vec, JLIN, k), _at(vec, JDOT, k)
            h = _cross(ang_i, J_lin_k)  # ω_i × ∂p/∂q_k
            h_dot = _add(_cross(dang_i, J_lin_k), _cross(ang_i, Jdot_lin_k))
            if ancestor[k, i] > 0.0:  # ∂S_i/∂q_k and its rate, shifted to p
                lin_k, ang_k, dlin_k, dang_k = _at(vec, LIN, k), _at(vec, ANG, k), _at(vec, DLIN, k), _at(vec, DANG, k)
                h_ang = _cross(ang_k, ang_i)
                h_dot_ang = _add(_cross(dang_k, ang_i), _cross(ang_k, dang_i))
                h = _add(h, _cross(ang_k, lin_i), _cross(lin_k, ang_i), _cross(h_ang, P))
                h_dot = _add(h_dot, _cross(dang_k, lin_i), _cross(dlin_k, ang_i), _cross(ang_k, dlin_i),
                             _cross(lin_k, dang_i), _cross(h_dot_ang, P), _cross(h_ang, P_dot))  # fmt: skip
                for a in range(3):
                    H[i, k, 3 + a], H_dot[i, k, 3 + a] = h_ang[a], h_dot_ang[a]
            for a in range(3):
                H[i, k, a], H_dot[i, k, a] = h[a], h_dot[a]
    return J, Jdot, H, H_dot


@kernel
def _manipulability(J, Jdot, H, H_dot, v):  # noqa: ANN001, ANN202
    """μ = sqrt(det A), A = J Jᵀ, its gradient, μ̇ and the gradient's rate along v (H, Ḣ as `_tool_derivatives`).

    ∂μ/∂q_k = μ g_k with g_k = tr(J† ∂J/∂q_k) = Σ_{i,a} H[i,k,a] W[a,i], W = A⁻¹ J (= J†ᵀ); then
    d/dt ∂μ/∂q_k = μ̇ g_k + μ ġ_k, ġ_k = Σ Ḣ[i,k,a] W[a,i] + H[i,k,a] Ẇ[a,i], Ẇ = A⁻¹ (J̇ − Ȧ W). All zero where
    J loses rank (μ = 0)."""
    rows, n = J.shape
    L, ok = cholesky(a_bt(J, J))
    grad, grad_dot = np.zeros(n), np.zeros(n)
    if not ok:
        return 0.0, grad, 0.0, grad_dot
    mu = 1.0
    for a in range(rows):
        mu *= L[a, a]  # det(JJᵀ) = Π L_aa²
    W = cho_solve(L, J)
    JdotJT = a_bt(Jdot, J)
    W_dot = cho_solve(L, Jdot - mat_mat(JdotJT + JdotJT.T, W))
    g, g_dot = np.zeros(n), np.zeros(n)
    for i in range(n):
        for k in range(n):
            s = s_dot = 0.0
            for a in range(rows):
                s += H[i, k, a] * W[a, i]
                s_dot += H_dot[i, k, a] * W[a, i] + H[i, k, a] * W_dot[a, i]
            g[k] += s
            g_dot[k] += s_dot
    grad[:] = mu * g
    mu_dot = np.dot(grad, v)
    grad_dot[:] = mu_dot * g + mu * g_dot
    return mu, grad, mu_dot, grad_dot


@kernel
def _task_space(out, layout, q, v, M_upper, C, g, S, dS, R_joint, p_joint, R_frame, p_frame, in_chain, ancestor):  # noqa: ANN001, ANN201
    """Fill the `Terms` buffer `out` (viewed as one record of the `layout` dtype) from q, v and pinocchio's
    M (upper triangle), C, g, the joints' world Jacobians S and their rate Ṡ, and the tool joint's placement
    (R_joint, p_joint) with the tool frame's on it (R_frame, p_frame): the tool's R = R_joint R_frame and
    p = R_joint p_frame + p_joint, J, J̇ (`_tool_derivatives`), nle = C v + g, M⁻¹ (Cholesky), Λ, Λ⁻¹ = J M⁻¹ Jᵀ, J̄ = M⁻¹ Jᵀ Λ,
    Q = J M⁻¹ C − J̇, singular, ξ = J v, J̇ v, μ, ∂μ/∂q and its rate (`_manipulability`), μ̇ and J̇_μ v, the
    kinetic energy and the largest joint speed. False, and nothing filled, if q or v is not finite."""
    if not (np.isfinite(q).all() and np.isfinite(v).all()):
        return False
    t = out.view(layout)[0]
    R = mat_mat(R_joint, R_frame)
    p = mat_vec(R_joint, p_frame) + p_joint
    J, Jdot, H, H_dot = _tool_derivatives(S, dS, p, v, in_chain, ancestor)
    t.q[:] = q
    t.v[:] = v
    M = symmetric_from_upper(M_upper)
    t.M[:, :] = M
    t.C[:, :] = C  # a C-ordered copy of pinocchio's (column-major, reused) buffer
    t.g[:] = g
    t.nle[:] = mat_vec(t.C, v) + g
    t.J[:, :] = J
    t.Jdot[:, :] = Jdot
    t.Jdot_v[:] = mat_vec(Jdot, v)
    t.R[:, :] = R
    t.p[:] = p
    t.xi[:] = mat_vec(J, v)
    Minv = spd_inverse(M)[0]
    t.Minv[:, :] = Minv
    Minv_JT = a_bt(Minv, J)
    Lambda_inv = mat_mat(J, Minv_JT)
    Lambda_inv = 0.5 * (Lambda_inv + Lambda_inv.T)
    t.Lambda_inv[:, :] = Lambda_inv
    Lambda, singular = spd_inverse(Lambda_inv, SINGULAR_RCOND)
    t.singular = 1.0 if singular else 0.0
    t.Lambda[:, :] = Lambda
    t.Jbar[:, :] = mat_mat(Minv_JT, Lambda)
    N_Minv = Minv - a_bt(t.Jbar, Minv_JT)  # J M⁻¹ = (M⁻¹ Jᵀ)ᵀ
    t.N_Minv[:, :] = 0.5 * (N_Minv + N_Minv.T)
    t.Q[:, :] = mat_mat(J, mat_mat(Minv, t.C)) - Jdot
    mu, J_mu, mu_dot, Jdot_mu = _manipulability(J, Jdot, H, H_dot, v)
    t.mu = mu
    t.J_mu[:] = J_mu
    t.Jdot_mu[:] = Jdot_mu
    t.mu_dot = mu_dot
    t.Jdot_mu_v = np.dot(Jdot_mu, v)
    t.kinetic_energy = 0.5 * np.dot(v, mat_vec(M, v))
    t.max_speed = np.abs(v).max()
    return True
