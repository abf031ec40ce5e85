"""Inverse kinematics for the Panda's TCP with pydrake's InverseKinematics, within the joint limits.

`plant` is the arm's controller model (7 positions: the arm joints; see
ram_drake.station.panda_sim_driver.make_arm_controller_plant) with a `panda_tcp` frame. Poses are
4x4 X_WG of the TCP frame G (z approach, y closing axis) in the world W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from ram_drake import panda

# The TCP cannot be further from the shoulder (the link2 origin) than the sum of the arm's segment
# lengths from there (DH: 0.316, 0.0825, |(0.0825, 0.384)|, 0.088, then flange + TCP): a true upper
# bound. Targets beyond it are rejected before the solver is asked.
MAX_REACH = float(
    panda.DH_D[2]
    + panda.DH_A[3]
    + np.hypot(panda.DH_A[4], panda.DH_D[4])
    + panda.DH_A[6]
    + panda.FLANGE_D
    + panda.TCP_OFFSET
)


class IKError(ValueError):
    """No joint configuration within the Panda's limits reaches the requested TCP pose."""


@dataclass(frozen=True)
class IKSettings:
    position_tolerance: float = 1e-3  # m, box half-width about the target position
    orientation_tolerance: float = 0.02  # rad, angle between the TCP and target orientations
    joint_margin: float = 0.02  # rad, kept clear of each position limit
    restarts: int = 6  # extra random initial guesses after the seed and the home pose
    random_seed: int = 0


def solve_tcp_ik(
    plant: MultibodyPlant,
    X_WG: np.ndarray,
    q_seed: np.ndarray,
    q_nominal: np.ndarray | None = None,
    settings: IKSettings | None = None,
) -> np.ndarray:
    """Joint angles (7,) placing panda_tcp at X_WG, near q_nominal (default q_seed).

    Tries q_seed, then the home pose, then seeded random guesses. Raises IKError naming why when the
    pose is out of reach or no solution within the limits exists.
    """
    settings = settings or IKSettings()
    X_WG = np.asarray(X_WG, dtype=float)
    if X_WG.shape != (4, 4) or not np.all(np.isfinite(X_WG)):
        raise IKError(f"target pose must be a finite 4x4 matrix, got shape {X_WG.shape}")
    q_seed = np.asarray(q_seed, dtype=float)
    q_nominal = q_seed if q_nominal is None else np.asarray(q_nominal, dtype=float)
    context = plant.CreateDefaultContext()
    tcp = plant.GetFrameByName("panda_tcp")
    p_WG = X_WG[:3, 3]
    p_WShoulder = plant.GetFrameByName("panda_link2").CalcPoseInWorld(context).translation()
    reach = float(np.linalg.norm(p_WG - p_WShoulder))
    if reach > MAX_REACH:
        raise IKError(
            f"TCP target {np.round(p_WG, 3).tolist()} is {reach:.3f} m from the shoulder; the Panda "
            f"reaches at most {MAX_REACH:.3f} m"
        )
    R_WG = RotationMatrix(_orthonormalized(X_WG[:3, :3]))
    lower = panda.Q_MIN + settings.joint_margin
    upper = panda.Q_MAX - settings.joint_margin
    rng = np.random.default_rng(settings.random_seed)
    guesses = [np.clip(q_seed, lower, upper), panda.Q_HOME]
    guesses += [rng.uniform(lower, upper) for _ in range(settings.restarts)]
    best_violation = np.inf
    for guess in guesses:
        ik = InverseKinematics(plant, context, with_joint_limits=False)
        q = ik.q()
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(lower, upper, q)
        tolerance = np.full(3, settings.position_tolerance)
        ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p_WG - tolerance, p_WG + tolerance)
        ik.AddOrientationConstraint(
            plant.world_frame(), R_WG, tcp, RotationMatrix(), settings.orientation_tolerance
        )
        prog.AddQuadraticErrorCost(np.eye(panda.NUM_JOINTS), q_nominal, q)
        prog.SetInitialGuess(q, guess)
        result = Solve(prog)
        if result.is_success():
            return result.GetSolution(q)
        best_violation = min(best_violation, _pose_error(plant, context, result.GetSolution(q), X_WG))
    raise IKError(
        f"no joint configuration within the limits (margin {settings.joint_margin} rad) puts the TCP at "
        f"{np.round(p_WG, 3).tolist()} with the requested orientation; closest attempt missed by "
        f"{best_violation:.3f} (m + rad) after {len(guesses)} initial guesses"
    )


def tcp_pose(plant: MultibodyPlant, q: np.ndarray) -> np.ndarray:
    """X_WG (4x4) of panda_tcp at joint angles q."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q, dtype=float))
    return plant.GetFrameByName("panda_tcp").CalcPoseInWorld(context).GetAsMatrix4()


def _pose_error(plant: MultibodyPlant, context, q: np.ndarray, X_WG: np.ndarray) -> float:
    plant.SetPositions(context, q)
    X = plant.GetFrameByName("panda_tcp").CalcPoseInWorld(context)
    target = RigidTransform(RotationMatrix(_orthonormalized(X_WG[:3, :3])), X_WG[:3, 3])
    position = np.linalg.norm(X.translation() - target.translation())
    angle = (X.rotation().inverse() @ target.rotation()).ToAngleAxis().angle()
    return float(position + angle)


def _orthonormalized(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        raise IKError("target rotation is a reflection (determinant < 0)")
    return R
