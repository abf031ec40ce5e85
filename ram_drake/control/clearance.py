"""Whether the robot keeps clear of the scene it sees: at a posture and on the way to one.

The robot is a set of capsules: the arm links' collision capsules (panda.arm_capsules, the model's
own) and the hand's (the hand body across the fingers' motion, and each open finger), all from the
DH kinematics, so a check costs no Drake call. Points are in the arm's base frame, which the
station welds at the world origin.

A joint motion between two rest postures follows the straight line in joint space
(trajectory.plan_joint_motion synchronises the joints' phases), so the way from where the arm waits
to a pre-grasp is checked at postures along that line. When the line would take the arm or the hand
through the scene (a wrist swept through the drawer above the one to open, on the way from the
perception posture), the way goes through a via posture instead: the pre-grasp pose backed off
along its approach, where the straight lines to it and from it on to the pre-grasp are clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from ram_drake import panda
from ram_drake.control.grasp import FINGER_LENGTH, FINGERTIP_Z, HAND_BODY_SIZE, HAND_FRONT_Z
from ram_drake.control.ik import IKError, IKSettings, solve_tcp_ik
from ram_drake.geometry import voxel_downsample
from ram_drake.panda import HAND_OPENING_MAX

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant

_PALM_RADIUS = 0.5 * max(HAND_BODY_SIZE[0], HAND_BODY_SIZE[2])
_FINGER_RADIUS = 0.012  # m: a finger (~20 x 20 mm) as a capsule along its length
# The hand's capsules in the TCP frame G (z_G along the fingers, y_G across them): start, end, radius.
HAND_CAPSULES_G = (
    (  # the hand body behind the fingers, across y_G
        np.array([0.0, -0.5 * HAND_BODY_SIZE[1] + _PALM_RADIUS, HAND_FRONT_Z - _PALM_RADIUS]),
        np.array([0.0, 0.5 * HAND_BODY_SIZE[1] - _PALM_RADIUS, HAND_FRONT_Z - _PALM_RADIUS]),
        _PALM_RADIUS,
    ),
    *(
        (
            np.array([0.0, side * 0.5 * HAND_OPENING_MAX, FINGERTIP_Z - FINGER_LENGTH]),
            np.array([0.0, side * 0.5 * HAND_OPENING_MAX, FINGERTIP_Z]),
            _FINGER_RADIUS,
        )
        for side in (-1.0, 1.0)
    ),
)


@dataclass(frozen=True)
class ClearanceConfig:
    clearance: float = 0.01  # m every capsule keeps from the scene's points on the way
    voxel_size: float = 0.01  # m: the scene is checked on this grid (way_points)
    # Postures along a joint line are checked at most this far apart (rad, the largest joint's step:
    # a hand 0.8 m from the joint moves 1.6 cm).
    max_joint_step: float = 0.02  # rad
    # Via postures tried when the straight way is not clear: the pre-grasp pose backed off along its
    # approach by these distances (m), in order.
    via_distances: tuple[float, ...] = (0.15, 0.30)
    ik: IKSettings = IKSettings()


def way_points(cloud: np.ndarray, config: ClearanceConfig) -> cKDTree:
    """The scene's points (N, 3) on config.voxel_size's grid, in a cKDTree: what clear_way checks."""
    if len(cloud) == 0:
        return cKDTree(np.zeros((0, 3)))
    return cKDTree(voxel_downsample(np.asarray(cloud, dtype=float), None, config.voxel_size)[0])


def robot_capsules(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm's and the open hand's capsules at q, in the base frame: starts (L, 3), ends (L, 3),
    radii (L,); starts and ends (S, L, 3) for S postures q (S, 7)."""
    starts, ends, radii = panda.arm_capsules(q)
    X_BG = panda.forward_kinematics_dh(q)[-1]
    R, p = X_BG[..., None, :3, :3], X_BG[..., None, :3, 3]
    hand_starts = (R @ np.array([start for start, _, _ in HAND_CAPSULES_G])[..., None])[..., 0] + p
    hand_ends = (R @ np.array([end for _, end, _ in HAND_CAPSULES_G])[..., None])[..., 0] + p
    hand_radii = [radius for _, _, radius in HAND_CAPSULES_G]
    return (
        np.concatenate([starts, hand_starts], axis=-2),
        np.concatenate([ends, hand_ends], axis=-2),
        np.concatenate([radii, hand_radii]),
    )


def capsules_meet(
    points: np.ndarray | cKDTree, capsules: tuple[np.ndarray, np.ndarray, np.ndarray], clearance: float
) -> bool:
    """Whether any point (N, 3) lies within clearance of any of the capsules (starts, ends, radii).
    Given the points' cKDTree, only those inside a capsule's bounding ball are looked at."""
    starts, ends, radii = capsules
    if isinstance(points, cKDTree):
        reach = 0.5 * np.linalg.norm(ends - starts, axis=-1) + radii + clearance
        near = points.query_ball_point(0.5 * (starts + ends), reach)
        indices = np.unique(np.concatenate([np.asarray(n, dtype=int) for n in near]))
        points = points.data[indices]
    axes = ends - starts  # (L, 3)
    offsets = points[:, None, :] - starts[None]  # (N, L, 3)
    along = np.clip(np.einsum("nlk,lk->nl", offsets, axes) / np.einsum("lk,lk->l", axes, axes), 0.0, 1.0)
    gaps = offsets - along[..., None] * axes[None]
    return bool(np.any(np.einsum("nlk,nlk->nl", gaps, gaps) < (radii + clearance) ** 2))


def arm_meets(points: np.ndarray | cKDTree, q: np.ndarray, clearance: float) -> bool:
    """Whether any point (N, 3, or their cKDTree) lies within clearance of the arm links' collision
    capsules at q."""
    return capsules_meet(points, panda.arm_capsules(q), clearance)


def line_meets(
    points: np.ndarray | cKDTree, q_from: np.ndarray, q_to: np.ndarray, config: ClearanceConfig
) -> bool:
    """Whether the arm or the hand meets the points (or their cKDTree) anywhere on the joint line
    from q_from up to (not including) q_to: the goal itself is the caller's to check (a pre-grasp's
    hand is checked finely by the grasp sampler). All postures' capsules come in one kinematics
    pass and one tree query; only the postures with points inside a capsule's bounding ball are
    checked exactly, so the way far from the scene costs next to nothing."""
    tree = points if isinstance(points, cKDTree) else cKDTree(np.asarray(points, dtype=float).reshape(-1, 3))
    if tree.n == 0:
        return False
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    steps = max(1, int(np.ceil(np.abs(q_to - q_from).max() / config.max_joint_step)))
    postures = q_from + (np.arange(steps) / steps)[:, None] * (q_to - q_from)
    starts, ends, radii = robot_capsules(postures)  # (S, L, 3), (S, L, 3), (L,)
    reach = 0.5 * np.linalg.norm(ends - starts, axis=-1) + radii + config.clearance  # (S, L)
    counts = tree.query_ball_point(
        (0.5 * (starts + ends)).reshape(-1, 3), reach.reshape(-1), return_length=True
    )
    return any(
        capsules_meet(tree, (starts[k], ends[k], radii), config.clearance)
        for k in np.flatnonzero(counts.reshape(steps, -1).any(axis=1))
    )


def clear_way(
    plant: MultibodyPlant,
    points: np.ndarray | cKDTree,
    q_from: np.ndarray,
    q_pregrasp: np.ndarray,
    X_WG_pregrasp: np.ndarray,
    config: ClearanceConfig = ClearanceConfig(),
) -> tuple[bool, np.ndarray | None]:
    """How the arm gets from q_from to the pre-grasp without meeting the points (way_points of the
    scene): (clear, q_via).

    (True, None): the straight joint line is clear. (True, q_via): the lines through q_via, the
    pre-grasp pose backed off along its approach (config.via_distances), are. (False, None): neither.
    """
    if not isinstance(points, cKDTree):
        points = cKDTree(np.asarray(points, dtype=float).reshape(-1, 3))
    if points.n == 0 or not line_meets(points, q_from, q_pregrasp, config):
        return True, None
    approach_W = X_WG_pregrasp[:3, 2]
    for distance in config.via_distances:
        X_WG_via = X_WG_pregrasp.copy()
        X_WG_via[:3, 3] -= distance * approach_W
        try:
            q_via = solve_tcp_ik(plant, X_WG_via, q_pregrasp, settings=config.ik)
        except IKError:
            continue
        if capsules_meet(points, robot_capsules(q_via), config.clearance):
            continue
        if not (line_meets(points, q_from, q_via, config) or line_meets(points, q_via, q_pregrasp, config)):
            return True, q_via
    return False, None
