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

The laws run at every control tick (hundreds of times per simulated second), so they use closed
forms and a few small LAPACK calls: no pseudo-inverses by SVD, no scipy Rotation objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ram_drake.control.vectors import as_vector
from ram_drake.panda import DTAU_MAX, TAU_MAX

_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


class ImpedanceError(ValueError):
    """Gains, states or dynamics terms passed to an impedance law are malformed."""


def _vector(name: str, value: np.ndarray | float, n: int) -> np.ndarray:
    """value as an (n,) float array (a scalar is repeated); finiteness is checked on the law's result."""
    return as_vector(name, value, n, ImpedanceError, scalar=True, finite=False)


def _finite(result: np.ndarray, **inputs: np.ndarray | None) -> np.ndarray:
    """result, if finite; else an ImpedanceError naming the first non-finite input.

    The laws' arithmetic carries a NaN or infinity from any input into the result, so one check of
    the result replaces one check per input on the path every control tick takes.
    """
    if np.isfinite(result).all():
        return result
    for name, value in inputs.items():
        if value is not None and not np.isfinite(value).all():
            raise ImpedanceError(f"{name} must be finite, got {value}")
    raise ImpedanceError(f"the result is not finite ({result}): inputs beyond floating-point range")


def _eigh(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors of a symmetric matrix (LAPACK dsyevd directly)."""
    eigenvalues, eigenvectors, info = lapack.dsyevd(A)
    if info != 0:
        raise ImpedanceError(f"eigen-decomposition failed (LAPACK info {info}) for {A}")
    return eigenvalues, eigenvectors


def _matrix_sqrt(K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eigenvalues, square root) of a symmetric positive semi-definite matrix (negative eigenvalues,
    round-off, count as zero in the root)."""
    eigenvalues, eigenvectors = _eigh(K)
    return eigenvalues, (eigenvectors * np.sqrt(np.maximum(eigenvalues, 0.0))) @ eigenvectors.T


def _solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B for a symmetric positive definite A (Cholesky); the pseudo-inverse where A is singular."""
    _, solution, info = lapack.dposv(A, B)
    if info == 0:
        return solution
    return np.linalg.pinv(A, hermitian=True) @ B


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
    q_desired, q = _vector("q_desired", q_desired, n), _vector("q", q, n)
    dq_desired, dq = _vector("dq_desired", dq_desired, n), _vector("dq", dq, n)
    coriolis = _vector("coriolis", coriolis, n)
    tau = K * (q_desired - q) + D * (dq_desired - dq) + coriolis
    if gravity is not None:
        gravity = _vector("gravity", gravity, n)
        tau -= gravity
    return _finite(
        tau,
        stiffness=K,
        damping=D,
        q_desired=q_desired,
        q=q,
        dq_desired=dq_desired,
        dq=dq,
        coriolis=coriolis,
        gravity=gravity,
    )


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
        norm = math.sqrt(float(direction_W @ direction_W)) if direction_W.shape == (3,) else 0.0
        if not (math.isfinite(norm) and norm >= 1e-9):
            raise ImpedanceError(f"direction_W must be a non-zero finite 3-vector, got {direction_W}")
        if min(along, across, rotational, nullspace_stiffness, damping_ratio) < 0:
            raise ImpedanceError("stiffnesses and damping_ratio must be >= 0")
        u = direction_W / norm
        along_part = u[:, None] * u
        across_part = _EYE3 - along_part
        # K and sqrt(K) share the projectors onto u and its complement: no eigen-decomposition needed.
        return cls._from_blocks(
            rotational,
            along * along_part + across * across_part,
            math.sqrt(along) * along_part + math.sqrt(across) * across_part,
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
        if K_translational.shape != (3, 3) or not np.all(  # np.allclose's tolerances, without its overhead
            np.abs(K_translational - K_translational.T) <= 1e-8 + 1e-5 * np.abs(K_translational.T)
        ):
            raise ImpedanceError("the translational stiffness must be a symmetric 3x3 matrix")
        eigenvalues, root = _matrix_sqrt(K_translational)
        if eigenvalues.min() < -1e-9 or rotational < 0 or nullspace_stiffness < 0 or damping_ratio < 0:
            raise ImpedanceError("stiffnesses must be positive semi-definite / >= 0")
        return cls._from_blocks(rotational, K_translational, root, damping_ratio, nullspace_stiffness)

    @classmethod
    def _from_blocks(
        cls,
        rotational: float,
        K_translational: np.ndarray,
        K_translational_root: np.ndarray,
        damping_ratio: float,
        nullspace_stiffness: float,
    ) -> CartesianImpedanceGains:
        K = np.zeros((6, 6))
        K[:3, :3] = rotational * _EYE3
        K[3:, 3:] = K_translational
        D = np.zeros((6, 6))
        D[:3, :3] = (2.0 * damping_ratio * math.sqrt(rotational)) * _EYE3
        D[3:, 3:] = (2.0 * damping_ratio) * K_translational_root
        return cls(K, D, nullspace_stiffness, 2.0 * damping_ratio * math.sqrt(nullspace_stiffness))


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """theta k (3,) with R = exp([theta k]), theta in [0, pi]: the logarithm of a rotation matrix.

    Closed form: sin(theta) k from the skew part, cos(theta) from the trace; near theta = pi, where
    the skew part vanishes, the axis comes from the symmetric part instead.
    """
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin_theta = math.sqrt(float(w @ w))
    cos_theta = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    theta = math.atan2(sin_theta, cos_theta)
    if cos_theta > -0.9:  # theta < ~154 deg: theta / sin(theta) is well conditioned
        return w * (theta / sin_theta) if sin_theta > 1e-12 else w
    # (R + R^T) / 2 - cos(theta) I = (1 - cos(theta)) k k^T: its largest column is along k.
    B = 0.5 * (R + R.T) - cos_theta * _EYE3
    i = int(np.argmax(np.diag(B)))
    k = B[:, i] / math.sqrt(float(B[:, i] @ B[:, i]))
    return theta * (k if k @ w >= 0.0 else -k)


def pose_error(X_WG: np.ndarray, X_WGd: np.ndarray) -> np.ndarray:
    """e = [theta k; p_WGd - p_WG] (6,): the rotation vector with exp([theta k]) R_WG = R_WGd, in W."""
    X_WG, X_WGd = np.asarray(X_WG, dtype=float), np.asarray(X_WGd, dtype=float)
    if X_WG.shape != (4, 4) or X_WGd.shape != (4, 4):
        raise ImpedanceError(f"poses must be 4x4, got {X_WG.shape} and {X_WGd.shape}")
    error = np.empty(6)
    error[:3] = rotation_vector(X_WGd[:3, :3] @ X_WG[:3, :3].T)
    error[3:] = X_WGd[:3, 3] - X_WG[:3, 3]
    return error


def nullspace_projector_transpose(J: np.ndarray, mass_matrix: np.ndarray | None = None) -> np.ndarray:
    """N^T = I - J^T J#^T (n, n): torques through it create no task-space force F = J#^T tau.

    J# is the Moore-Penrose pseudoinverse J^T (J J^T)^-1 (J of full row rank), or with mass_matrix
    the dynamically consistent one M^-1 J^T (J M^-1 J^T)^-1 (then the torques also cause no
    task-space acceleration).
    """
    J = np.asarray(J, dtype=float)
    return _nullspace_torque(J, np.eye(J.shape[1]), mass_matrix)


def _nullspace_torque(J: np.ndarray, tau: np.ndarray, mass_matrix: np.ndarray | None) -> np.ndarray:
    """N^T tau (tau a vector, or a matrix of column vectors), without forming N^T."""
    if mass_matrix is None:  # J#^T tau = (J J^T)^-1 J tau
        return tau - J.T @ _solve_spd(J @ J.T, J @ tau)
    M_inv_JT = _solve_spd(np.asarray(mass_matrix, dtype=float), J.T)  # J#^T = Lambda J M^-1
    return tau - J.T @ _solve_spd(J @ M_inv_JT, M_inv_JT.T @ tau)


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
    q_nullspace, coriolis = _vector("q_nullspace", q_nullspace, n), _vector("coriolis", coriolis, n)
    V_desired = None if V_WGd is None else _vector("V_WGd", V_WGd, 6)
    if gains.stiffness.shape != (6, 6) or gains.damping.shape != (6, 6):
        raise ImpedanceError("Cartesian stiffness and damping must be 6x6")
    V_error = -(J @ dq) if V_desired is None else V_desired - J @ dq
    wrench = gains.stiffness @ pose_error(X_WG, X_WGd) + gains.damping @ V_error
    tau_nullspace = gains.nullspace_stiffness * (q_nullspace - q) - gains.nullspace_damping * dq
    tau = J.T @ wrench + _nullspace_torque(J, tau_nullspace, mass_matrix) + coriolis
    if gravity is not None:
        gravity = _vector("gravity", gravity, n)
        tau -= gravity
    return _finite(
        tau,
        X_WG=X_WG,
        X_WGd=X_WGd,
        J_WG=J,
        q=q,
        dq=dq,
        q_nullspace=q_nullspace,
        stiffness=gains.stiffness,
        damping=gains.damping,
        coriolis=coriolis,
        gravity=gravity,
        V_WGd=V_desired,
        mass_matrix=mass_matrix,
    )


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
    if not (math.isfinite(dt) and dt > 0):
        raise ImpedanceError(f"control period dt must be > 0 s, got {dt}")
    n = len(np.atleast_1d(tau))
    tau, tau_prev = _vector("tau", tau, n), _vector("tau_prev", tau_prev, n)
    tau_max = _vector("tau_max", tau_max, n)
    # Clipping would turn an infinite input into a finite command: check the inputs themselves.
    _finite(tau + tau_prev + tau_max, tau=tau, tau_prev=tau_prev, tau_max=tau_max)
    step = dtau_max * dt
    rate_limited = tau_prev + np.minimum(np.maximum(tau - tau_prev, -step), step)
    return np.minimum(np.maximum(rate_limited, -tau_max), tau_max)


def inertia_shaped_damping(
    gains: CartesianImpedanceGains, J_WG: np.ndarray, mass_matrix: np.ndarray, damping_ratio: float
) -> CartesianImpedanceGains:
    """Replace the damping with D = 2 zeta Lambda^1/2 (Lambda^-1/2 K Lambda^-1/2)^1/2 Lambda^1/2.

    Lambda = (J M^-1 J^T)^-1 is the TCP's apparent inertia. For unit inertia this is the familiar
    2 zeta sqrt(K); with the arm's real inertia (2-5 kg at the TCP) it keeps the response critically
    damped at zeta = 1, where 2 sqrt(K) alone overshoots by ~20%.

    This is the unique symmetric positive definite D with D Lambda^-1 D = 4 zeta^2 K, computed with
    two symmetric eigen-decompositions and no matrix inverse: with Lambda^-1 = U diag(a) U^T and
    L = U diag(sqrt a) (so L L^T = Lambda^-1), D = 2 zeta L^-T (L^T K L)^1/2 L^-1.
    """
    J_WG = np.asarray(J_WG, dtype=float)
    inverse_inertia = J_WG @ _solve_spd(np.asarray(mass_matrix, dtype=float), J_WG.T)
    a, U = _eigh(0.5 * (inverse_inertia + inverse_inertia.T))
    # At a singular J: large but finite (a is ascending, a[-1] the largest).
    scale = np.sqrt(np.maximum(a, 1e-12 * max(float(a[-1]), 1e-12)))
    L = U * scale
    _, root = _matrix_sqrt(L.T @ gains.stiffness @ L)
    L_inv_T = U / scale
    damping = (2.0 * damping_ratio) * (L_inv_T @ root @ L_inv_T.T)
    # The constructor, not dataclasses.replace: this runs every control tick and replace costs more
    # than the eigen-decompositions.
    return CartesianImpedanceGains(
        gains.stiffness, damping, gains.nullspace_stiffness, gains.nullspace_damping
    )
