"""Impedance control laws for a torque-controlled arm, as pure functions over arrays.

The caller (a Drake LeafSystem, or a test) evaluates the robot's dynamics and passes plain arrays:
- `coriolis`: C(q, dq) dq, Nm, as MultibodyPlant.CalcBiasTerm returns it;
- `gravity`: tau_g(q), Nm, the generalized force gravity applies, as
  MultibodyPlant.CalcGravityGeneralizedForces returns it (compensated by subtracting it);
- `J_WG`: the (6, n) spatial-velocity Jacobian of the gripper frame G's origin in the world W, with
  the rotational rows first (MultibodyPlant.CalcJacobianSpatialVelocity, JacobianWrtVariable.kV);
- `mass_matrix`: M(q), kg m^2, when a dynamically consistent nullspace is wanted.

Spatial vectors follow Drake: [rotational; translational], expressed in W. Damping defaults to
2 zeta sqrt(K) (the franka_ros convention, critical for unit inertia at zeta = 1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from ram_drake.panda import DTAU_MAX, TAU_MAX


class ImpedanceError(ValueError):
    """Gains, states or dynamics terms passed to an impedance law are malformed."""


def _vector(name: str, value: np.ndarray | float, n: int) -> np.ndarray:
    vector = np.asarray(value, dtype=float)
    vector = np.full(n, float(vector)) if vector.ndim == 0 else vector.reshape(-1)
    if vector.shape != (n,):
        raise ImpedanceError(f"{name} must have {n} entries, got shape {np.shape(value)}")
    if not np.all(np.isfinite(vector)):
        raise ImpedanceError(f"{name} must be finite, got {vector}")
    return vector


def _matrix_sqrt(K: np.ndarray) -> np.ndarray:
    """Square root of a symmetric positive semi-definite matrix."""
    eigenvalues, eigenvectors = np.linalg.eigh(K)
    return (eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))) @ eigenvectors.T


@dataclass(frozen=True)
class JointImpedanceGains:
    """Per-joint stiffness (Nm/rad) and damping (Nm s/rad)."""

    stiffness: np.ndarray
    damping: np.ndarray

    @classmethod
    def from_stiffness(cls, stiffness: np.ndarray, damping_ratio: float = 1.0) -> JointImpedanceGains:
        """Damping 2 zeta sqrt(K) per joint."""
        stiffness = np.asarray(stiffness, dtype=float)
        if np.any(stiffness < 0) or damping_ratio < 0:
            raise ImpedanceError("stiffness and damping_ratio must be >= 0")
        return cls(stiffness, 2.0 * damping_ratio * np.sqrt(stiffness))


def joint_impedance_torque(
    q: np.ndarray,
    dq: np.ndarray,
    q_desired: np.ndarray,
    dq_desired: np.ndarray,
    gains: JointImpedanceGains,
    coriolis: np.ndarray,
    gravity: np.ndarray | None = None,
) -> np.ndarray:
    """tau = K (q_d - q) + D (dq_d - dq) + C(q, dq) dq - tau_g(q) (gravity term only if given), Nm."""
    n = len(np.atleast_1d(q))
    K = _vector("stiffness", gains.stiffness, n)
    D = _vector("damping", gains.damping, n)
    tau = (
        K * (_vector("q_desired", q_desired, n) - _vector("q", q, n))
        + D * (_vector("dq_desired", dq_desired, n) - _vector("dq", dq, n))
        + _vector("coriolis", coriolis, n)
    )
    if gravity is not None:
        tau -= _vector("gravity", gravity, n)
    return tau


@dataclass(frozen=True)
class CartesianImpedanceGains:
    """Task-space stiffness and damping (6x6, [rotational; translational], in W) and nullspace gains.

    Units: stiffness Nm/rad (rotational block) and N/m (translational block); damping Nm s/rad and
    N s/m; nullspace stiffness Nm/rad and damping Nm s/rad per joint.
    """

    stiffness: np.ndarray  # (6, 6)
    damping: np.ndarray  # (6, 6)
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = 2.0 * np.sqrt(10.0)

    @classmethod
    def isotropic(
        cls,
        translational: float = 600.0,
        rotational: float = 30.0,
        damping_ratio: float = 1.0,
        nullspace_stiffness: float = 10.0,
    ) -> CartesianImpedanceGains:
        """The same stiffness in every direction (defaults: 600 N/m, 30 Nm/rad), damping 2 zeta sqrt(K)."""
        return cls.from_translational_matrix(
            translational * np.eye(3), rotational, damping_ratio, nullspace_stiffness
        )

    @classmethod
    def for_pull(
        cls,
        direction_W: np.ndarray,
        along: float = 600.0,
        across: float = 50.0,
        rotational: float = 30.0,
        damping_ratio: float = 1.0,
        nullspace_stiffness: float = 10.0,
    ) -> CartesianImpedanceGains:
        """Stiff along a pull direction (N/m), soft across it so a drawer or door guides the hand."""
        direction_W = np.asarray(direction_W, dtype=float).reshape(-1)
        norm = np.linalg.norm(direction_W)
        if direction_W.shape != (3,) or not np.isfinite(norm) or norm < 1e-9:
            raise ImpedanceError(f"direction_W must be a non-zero finite 3-vector, got {direction_W}")
        u = direction_W / norm
        along_part = np.outer(u, u)
        return cls.from_translational_matrix(
            along * along_part + across * (np.eye(3) - along_part),
            rotational,
            damping_ratio,
            nullspace_stiffness,
        )

    @classmethod
    def from_translational_matrix(
        cls,
        K_translational: np.ndarray,
        rotational: float,
        damping_ratio: float = 1.0,
        nullspace_stiffness: float = 10.0,
    ) -> CartesianImpedanceGains:
        """A 3x3 symmetric translational stiffness (N/m, in W) and an isotropic rotational one."""
        K_translational = np.asarray(K_translational, dtype=float)
        if K_translational.shape != (3, 3) or not np.allclose(K_translational, K_translational.T):
            raise ImpedanceError("the translational stiffness must be a symmetric 3x3 matrix")
        if np.linalg.eigvalsh(K_translational).min() < -1e-9 or rotational < 0 or nullspace_stiffness < 0:
            raise ImpedanceError("stiffnesses must be positive semi-definite / >= 0")
        K = np.zeros((6, 6))
        K[:3, :3] = rotational * np.eye(3)
        K[3:, 3:] = K_translational
        return cls(
            K,
            2.0 * damping_ratio * _matrix_sqrt(K),
            nullspace_stiffness,
            2.0 * damping_ratio * np.sqrt(nullspace_stiffness),
        )


def pose_error(X_WG: np.ndarray, X_WGd: np.ndarray) -> np.ndarray:
    """e = [theta k; p_WGd - p_WG] (6,): the rotation vector with exp([theta k]) R_WG = R_WGd, in W."""
    X_WG, X_WGd = np.asarray(X_WG, dtype=float), np.asarray(X_WGd, dtype=float)
    if X_WG.shape != (4, 4) or X_WGd.shape != (4, 4):
        raise ImpedanceError(f"poses must be 4x4, got {X_WG.shape} and {X_WGd.shape}")
    rotation_W = Rotation.from_matrix(X_WGd[:3, :3] @ X_WG[:3, :3].T).as_rotvec()
    return np.concatenate([rotation_W, X_WGd[:3, 3] - X_WG[:3, 3]])


def nullspace_projector_transpose(J: np.ndarray, mass_matrix: np.ndarray | None = None) -> np.ndarray:
    """N^T = I - J^T J#^T (n, n): torques through it create no task-space force F = J#^T tau.

    J# is the Moore-Penrose pseudoinverse, or with mass_matrix the dynamically consistent one
    M^-1 J^T (J M^-1 J^T)^-1 (then the torques also cause no task-space acceleration).
    """
    J = np.asarray(J, dtype=float)
    if mass_matrix is None:
        J_pinv = np.linalg.pinv(J)
    else:
        M_inv = np.linalg.inv(np.asarray(mass_matrix, dtype=float))
        J_pinv = M_inv @ J.T @ np.linalg.pinv(J @ M_inv @ J.T)
    return np.eye(J.shape[1]) - J.T @ J_pinv.T


def cartesian_impedance_torque(
    X_WG: np.ndarray,
    X_WGd: np.ndarray,
    J_WG: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    q_nullspace: np.ndarray,
    gains: CartesianImpedanceGains,
    coriolis: np.ndarray,
    gravity: np.ndarray | None = None,
    V_WGd: np.ndarray | None = None,
    mass_matrix: np.ndarray | None = None,
) -> np.ndarray:
    """Joint torques (n,) Nm pulling the gripper G towards X_WGd.

    tau = J^T (K e + D (V_d - J dq)) + N^T (K_ns (q_ns - q) - D_ns dq) + C(q, dq) dq - tau_g(q),
    with e = pose_error(X_WG, X_WGd) and V_d = V_WGd (default zero); the gravity term only if given.
    """
    J = np.asarray(J_WG, dtype=float)
    if J.ndim != 2 or J.shape[0] != 6:
        raise ImpedanceError(f"J_WG must be (6, n), got shape {J.shape}")
    n = J.shape[1]
    q, dq = _vector("q", q, n), _vector("dq", dq, n)
    V_desired = np.zeros(6) if V_WGd is None else _vector("V_WGd", V_WGd, 6)
    if gains.stiffness.shape != (6, 6) or gains.damping.shape != (6, 6):
        raise ImpedanceError("Cartesian stiffness and damping must be 6x6")
    wrench = gains.stiffness @ pose_error(X_WG, X_WGd) + gains.damping @ (V_desired - J @ dq)
    tau_nullspace = (
        gains.nullspace_stiffness * (_vector("q_nullspace", q_nullspace, n) - q)
        - gains.nullspace_damping * dq
    )
    tau = J.T @ wrench + nullspace_projector_transpose(J, mass_matrix) @ tau_nullspace
    tau += _vector("coriolis", coriolis, n)
    if gravity is not None:
        tau -= _vector("gravity", gravity, n)
    return tau


def limit_torque(
    tau: np.ndarray,
    tau_prev: np.ndarray,
    dt: float,
    tau_max: np.ndarray = TAU_MAX,
    dtau_max: float = DTAU_MAX,
) -> np.ndarray:
    """Clip a torque command to |tau - tau_prev| <= dtau_max dt (Nm/s x s), then to |tau| <= tau_max (Nm).

    When tau_prev is within tau_max the result satisfies both bounds exactly (saturating never moves
    the command further from tau_prev).
    """
    n = len(np.atleast_1d(tau))
    if not (np.isfinite(dt) and dt > 0):
        raise ImpedanceError(f"control period dt must be > 0 s, got {dt}")
    tau, tau_prev = _vector("tau", tau, n), _vector("tau_prev", tau_prev, n)
    tau_max = _vector("tau_max", tau_max, n)
    step = dtau_max * dt
    rate_limited = tau_prev + np.clip(tau - tau_prev, -step, step)
    return np.clip(rate_limited, -tau_max, tau_max)


def inertia_shaped_damping(
    gains: CartesianImpedanceGains, J_WG: np.ndarray, mass_matrix: np.ndarray, damping_ratio: float
) -> CartesianImpedanceGains:
    """Replace the damping with D = 2 zeta Lambda^1/2 (Lambda^-1/2 K Lambda^-1/2)^1/2 Lambda^1/2.

    Lambda = (J M^-1 J^T)^-1 is the TCP's apparent inertia. For unit inertia this is the familiar
    2 zeta sqrt(K); with the arm's real inertia (2-5 kg at the TCP) it keeps the response critically
    damped at zeta = 1, where 2 sqrt(K) alone overshoots by ~20%.
    """
    task_inertia = np.linalg.pinv(J_WG @ np.linalg.solve(mass_matrix, J_WG.T))
    root = _matrix_sqrt(0.5 * (task_inertia + task_inertia.T))
    inverse_root = np.linalg.pinv(root)
    damping = 2.0 * damping_ratio * root @ _matrix_sqrt(inverse_root @ gains.stiffness @ inverse_root) @ root
    return replace(gains, damping=damping)
