"""The controller's model of the arm: pinocchio built from the MJCF, one `Terms` snapshot per tick.

Everything a controller needs at (q, v) is computed once in `RobotModel.terms` and handed over as an
immutable record, so the controllers never call pinocchio themselves.

Conventions: J is the 6×nv Jacobian of the tool frame in LOCAL_WORLD_ALIGNED, rows [linear; angular];
twists ξ = J v are world-aligned and taken at the tool point.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.linalg

_LWA = pin.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, slots=True)
class Terms:
    """Model quantities at one state (q, v). Shapes: nv = 7 joints, 6 task coordinates."""

    q: np.ndarray  # (nv,) joint positions, rad
    v: np.ndarray  # (nv,) joint velocities, rad/s
    M: np.ndarray  # (nv, nv) joint-space inertia
    C: np.ndarray  # (nv, nv) Christoffel-consistent Coriolis matrix (Ṁ − 2C skew)
    g: np.ndarray  # (nv,) gravity torque
    J: np.ndarray  # (6, nv) tool Jacobian, world-aligned, [linear; angular]
    Jdot: np.ndarray  # (6, nv) time derivative of J along v
    Jdot_v: np.ndarray  # (6,) J̇ v
    R: np.ndarray  # (3, 3) tool orientation in the world
    p: np.ndarray  # (3,) tool position in the world, m
    xi: np.ndarray  # (6,) tool twist J v
    mu: float  # manipulability sqrt(det(J Jᵀ))
    J_mu: np.ndarray  # (nv,) ∂μ/∂q
    Jdot_mu: np.ndarray  # (nv,) d/dt ∂μ/∂q along v
    M_chol: tuple  # Cholesky factor of M, for scipy.linalg.cho_solve
    Lambda: np.ndarray  # (6, 6) task-space inertia (J M⁻¹ Jᵀ)⁻¹
    Lambda_inv: np.ndarray  # (6, 6) J M⁻¹ Jᵀ
    Jbar: np.ndarray  # (nv, 6) dynamically consistent inverse M⁻¹ Jᵀ Λ
    Q: np.ndarray  # (6, nv) J M⁻¹ C − J̇

    def solve_M(self, rhs: np.ndarray) -> np.ndarray:
        """M⁻¹ rhs by the cached Cholesky factor."""
        return scipy.linalg.cho_solve(self.M_chol, rhs, check_finite=False)


class ModelError(ValueError):
    """The MJCF cannot be used as the controller's model."""


class RobotModel:
    """Rigid-body model of a fixed-base, hinge-only arm with a named task frame."""

    def __init__(self, model: pin.Model, tool_frame: str = "tool") -> None:
        if model.nq != model.nv:
            raise ModelError(f"only hinge joints are supported (nq={model.nq}, nv={model.nv})")
        if not model.existFrame(tool_frame):
            raise ModelError(f"the model has no frame named {tool_frame!r}")
        self.model = model
        self.nv = model.nv
        self.tool_frame = tool_frame
        self._fid = model.getFrameId(tool_frame)
        self._data = model.createData()
        self._data_fd = model.createData()
        self._hessian_order = self._detect_hessian_order()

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
        q = np.array(q, dtype=float)
        v = np.array(v, dtype=float)
        m, d, fid = self.model, self._data, self._fid
        pin.computeAllTerms(m, d, q, v)  # M (upper triangle), nle, joint Jacobians, placements
        M = np.triu(d.M) + np.triu(d.M, 1).T
        C = pin.computeCoriolisMatrix(m, d, q, v).copy()
        g = pin.computeGeneralizedGravity(m, d, q).copy()
        pin.updateFramePlacement(m, d, fid)
        J = pin.getFrameJacobian(m, d, fid, _LWA)
        pin.computeJointJacobiansTimeVariation(m, d, q, v)
        Jdot = pin.getFrameJacobianTimeVariation(m, d, fid, _LWA)
        pose = d.oMf[fid]
        mu, J_mu = self._mu_gradient(d, J)
        Jdot_mu = self._mu_gradient_rate(q, v)

        M_chol = scipy.linalg.cho_factor(M, check_finite=False)
        Minv_JT = scipy.linalg.cho_solve(M_chol, J.T, check_finite=False)
        Lambda_inv = J @ Minv_JT
        Lambda = _spd_inverse(Lambda_inv)
        Jbar = Minv_JT @ Lambda
        Q = J @ scipy.linalg.cho_solve(M_chol, C, check_finite=False) - Jdot
        return Terms(
            q=q, v=v, M=M, C=C, g=g, J=J, Jdot=Jdot, Jdot_v=Jdot @ v,
            R=pose.rotation.copy(), p=pose.translation.copy(), xi=J @ v,
            mu=mu, J_mu=J_mu, Jdot_mu=Jdot_mu, M_chol=M_chol,
            Lambda=Lambda, Lambda_inv=Lambda_inv, Jbar=Jbar, Q=Q,
        )  # fmt: skip

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        """Tool pose at q (forward kinematics only)."""
        pin.framesForwardKinematics(self.model, self._data_fd, np.asarray(q, dtype=float))
        return pin.SE3(self._data_fd.oMf[self._fid])

    def manipulability(self, q: np.ndarray) -> float:
        """μ(q) = sqrt(det(J Jᵀ)) of the tool Jacobian."""
        d = self._data_fd
        pin.computeJointJacobians(self.model, d, np.asarray(q, dtype=float))
        J = pin.getFrameJacobian(self.model, d, self._fid, _LWA)
        return _mu(J)

    # -- manipulability and its derivatives -------------------------------------------------------

    def _hessian(self, data: pin.Data) -> np.ndarray:
        """H[a, i, k] = ∂J[a, i]/∂q_k, needs computeJointJacobians + computeJointKinematicHessians."""
        raw = pin.getFrameKinematicHessian(self.model, data, self._fid, _LWA)
        if self._hessian_order == "F":
            return np.reshape(raw.ravel(order="C"), raw.shape, order="F")
        return raw

    def _mu_gradient(self, data: pin.Data, J: np.ndarray) -> tuple[float, np.ndarray]:
        """μ and ∂μ/∂q_k = μ tr(∂J/∂q_k J†), J† = Jᵀ(JJᵀ)⁻¹, at the state already in `data`."""
        pin.computeJointKinematicHessians(self.model, data)
        H = self._hessian(data)
        JJt = J @ J.T
        mu = _mu(J)
        try:
            J_pinv_T = scipy.linalg.solve(JJt, J, assume_a="pos", check_finite=False)  # (J†)ᵀ
        except (np.linalg.LinAlgError, ValueError):
            J_pinv_T = np.linalg.pinv(J).T
        # tr(∂J/∂q_k J†) = Σ_{a,i} H[a,i,k] J†[i,a]
        return mu, mu * np.einsum("aik,ai->k", H, J_pinv_T)

    def _mu_gradient_at(self, q: np.ndarray) -> np.ndarray:
        d = self._data_fd
        pin.computeJointJacobians(self.model, d, q)
        J = pin.getFrameJacobian(self.model, d, self._fid, _LWA)
        return self._mu_gradient(d, J)[1]

    def _mu_gradient_rate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """J̇_μ = d/dt ∂μ/∂q along v: a central difference in q along v (stateless, no lag)."""
        speed = float(np.linalg.norm(v))
        if speed == 0.0:
            return np.zeros(self.nv)
        h = 1e-5 / speed  # step of 1e-5 rad in joint space: truncation and round-off both ≈ 1e-10
        return (self._mu_gradient_at(q + h * v) - self._mu_gradient_at(q - h * v)) / (2.0 * h)

    def _detect_hessian_order(self) -> str:
        """pinocchio 4.1 returns the kinematic Hessian's column-major buffer read in C order; find out
        which layout this build uses by one finite-difference column."""
        rng = np.random.default_rng(0)
        q = pin.randomConfiguration(self.model, -np.ones(self.nv), np.ones(self.nv)) + 0.1 * rng.standard_normal(self.nv)
        d = self._data_fd
        pin.computeJointJacobians(self.model, d, q)
        pin.computeJointKinematicHessians(self.model, d)
        raw = pin.getFrameKinematicHessian(self.model, d, self._fid, _LWA)
        k, h = self.nv - 2, 1e-6
        e = np.zeros(self.nv)
        e[k] = h
        fd = (self._jacobian_at(q + e) - self._jacobian_at(q - e)) / (2 * h)
        candidates = {"C": raw, "F": np.reshape(raw.ravel(order="C"), raw.shape, order="F")}
        errors = {order: np.abs(H[:, :, k] - fd).max() for order, H in candidates.items()}
        order = min(errors, key=errors.get)
        if errors[order] > 1e-6:
            raise ModelError(f"pinocchio's kinematic Hessian matches no known layout (errors {errors})")
        return order

    def _jacobian_at(self, q: np.ndarray) -> np.ndarray:
        d = self.model.createData()
        pin.computeJointJacobians(self.model, d, q)
        return pin.getFrameJacobian(self.model, d, self._fid, _LWA)


def _mu(J: np.ndarray) -> float:
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def _spd_inverse(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive (semi)definite matrix; pseudo-inverse once it is singular."""
    try:
        factor = scipy.linalg.cho_factor(A, check_finite=False)
        inv = scipy.linalg.cho_solve(factor, np.eye(A.shape[0]), check_finite=False)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(A, hermitian=True)
    return 0.5 * (inv + inv.T)
