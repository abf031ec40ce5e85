"""Grasp candidates for the Franka Panda hand, sampled on a point cloud.

RAM executes an affordance by grasping near the lifted contact point c3D (the authors: among dense
grasp proposals, the one closest by position) and then moving along tau3D. This module proposes
those grasps. Seed points are drawn with a caller-seeded numpy Generator, optionally within
`contact_radius` of a requested contact point p_WC (or within a shell about it, see
`sample_grasp_cloud`); each seed gives hand poses in one of two ways:

- antipodal (`sample_antipodal_grasps`): the opposite surface is searched along the seed's inward
  normal -n within the hand's opening (within `line_radius` of the normal line); the outermost such
  point whose normal lies inside the friction cone about the closing axis (half-angle atan(mu))
  becomes the second contact and -n the closing axis y_G; the hand is turned about y_G to several
  approach directions z_G (the first the closest to the preferred approach), TCP at the midpoint.
- enclosing (`sample_enclosing_grasps`), for single-view clouds whose far sides are unseen (a
  drawer handle seen from the front): the hand approaches along -n, the TCP half a pad length
  behind the seed, the closing axis turned about z_G; the grasp width is the extent of the points
  between the pads along y_G and the TCP is centred on it. Nothing checks the unseen far side.

Every pose is rejected when cloud points fall inside the open fingers or the hand body (swept back
along the approach by `approach_distance`; checked on a `collision_voxel_size` grid), or in the
fingers' closing path beyond the contacts, or when fewer than `min_points_between_pads` points lie
between the pads. All poses of a seed are checked in one batch of array operations. Survivors are scored
(antipodality, pad coverage, approach alignment) and ranked: by distance of the TCP to p_WC (in
bins of `distance_resolution`), then by score.

Gripper frame G is Drake's / Franka's `panda_tcp` frame: origin midway between the fingertip pads,
z_G the approach direction (pointing out of the hand, towards the object), y_G the closing axis
(along the fingers' motion), x_G = y_G x z_G. Units: metres; poses X_WG are 4x4 in the cloud's
frame W.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ram_drake.geometry import estimate_normals, voxel_downsample
from ram_drake.panda import HAND_OPENING_MAX

# Panda hand geometry in the gripper frame G (metres).
FINGER_PAD_WIDTH = 0.020  # along x_G
FINGER_PAD_THICKNESS = 0.008  # along y_G
FINGER_PAD_LENGTH = 0.020  # along z_G, centred on the TCP
FINGERTIP_Z = FINGER_PAD_LENGTH / 2  # the fingertips reach this far past the TCP along z_G
FINGER_LENGTH = 0.054  # along z_G, from the hand body's front face to the fingertip
HAND_FRONT_Z = FINGERTIP_Z - FINGER_LENGTH  # the hand body's front face (the fingers' base)
HAND_BODY_SIZE = (0.06, 0.20, 0.07)  # along x_G, y_G, z_G: the box behind the fingers
MAX_APPROACH_DISTANCE = 0.1  # the longest approach sweep the collision check supports
# Everything the hand occupies, swept along the longest approach, lies within this distance of the TCP.
HAND_REACH = float(
    np.linalg.norm(
        [
            HAND_BODY_SIZE[0] / 2,
            HAND_BODY_SIZE[1] / 2,
            FINGER_LENGTH + HAND_BODY_SIZE[2] + MAX_APPROACH_DISTANCE,
        ]
    )
)
PAD_COVERAGE_CELLS = 5  # the pad footprint is split into 5 x 5 cells to measure contact coverage


class GraspError(ValueError):
    """The cloud is unusable, or no grasp candidate survived (the message counts why)."""


@dataclass(frozen=True)
class GraspSamplerConfig:
    """Parameters of both samplers (lengths in metres)."""

    # Seed points tried. 150 planned as many oracle grasps (contact on the part), but RAM's contacts a
    # few cm off a mug's handle then ended in missed grasps where 300 lifted the mug.
    num_seeds: int = 300
    num_rotations: int = 8  # antipodal: approaches about the closing axis; enclosing: closing axes
    friction_coefficient: float = 0.7  # mu: the friction cone's half-angle is atan(mu)
    line_radius: float = 0.004  # how far from the seed's normal line the opposite contact may lie
    min_width: float = 0.003  # contacts closer than this are one surface, not two
    # Points this far beyond a contact along y_G are still contact; enclosing grasps at most this much
    # wider than their seed's narrowest are kept.
    closing_tolerance: float = 0.004
    min_points_between_pads: int = 10  # fewer: nothing solid to hold
    max_collision_points: int = 0  # cloud points allowed inside the hand (noise allowance)
    approach_opening: float = HAND_OPENING_MAX  # finger separation while approaching
    approach_distance: float = 0.05  # the hand travels this far along z_G into the grasp
    contact_radius: float = 0.05  # with p_WC: seeds and grasp centres within this distance
    distance_resolution: float = 0.005  # ranking: TCP distances to p_WC in bins this wide
    voxel_size: float = 0.003  # downsample the cloud to this voxel size first (0: keep all)
    collision_voxel_size: float = 0.006  # the hand body's collision check runs on this coarser grid
    normal_radius: float = 0.015  # normal estimation (geometry.estimate_normals): neighbourhood radius
    normal_max_nn: int = 30  # and at most this many neighbours
    antipodal_weight: float = 1.0
    coverage_weight: float = 0.5
    alignment_weight: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.approach_opening <= HAND_OPENING_MAX:
            raise GraspError(
                f"approach_opening must be in (0, {HAND_OPENING_MAX}] m, got {self.approach_opening}"
            )
        if not 0 <= self.approach_distance <= MAX_APPROACH_DISTANCE:
            raise GraspError(
                f"approach_distance must be in [0, {MAX_APPROACH_DISTANCE}] m, got {self.approach_distance}"
            )
        if self.num_seeds < 1 or self.num_rotations < 1 or self.friction_coefficient <= 0:
            raise GraspError("num_seeds and num_rotations must be >= 1 and friction_coefficient > 0")


@dataclass(frozen=True)
class GraspCandidate:
    """One hand pose: X_WG (4x4, panda_tcp frame: z approach, y closing axis), in the cloud's frame W.

    width: separation of the two contacts along y_G (m), what the fingers close to.
    p_WA, p_WB: the cloud points where the fingers close (the seed and the opposite contact for
    antipodal grasps; the outermost points between the pads for enclosing ones).
    score: in [0, 1], higher is better. distance_to_contact: TCP to p_WC (m), None without p_WC.
    kind: "antipodal" or "enclosing".
    """

    X_WG: np.ndarray
    width: float
    score: float
    distance_to_contact: float | None
    p_WA: np.ndarray
    p_WB: np.ndarray
    kind: str

    def pregrasp_pose(self, distance: float) -> np.ndarray:
        """X_WG backed off by `distance` (m) against the approach direction: where the approach starts."""
        X_WG = self.X_WG.copy()
        X_WG[:3, 3] -= distance * self.X_WG[:3, 2]
        return X_WG


def _validated_cloud(
    cloud_W: np.ndarray, normals_W: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    cloud_W = np.asarray(cloud_W, dtype=float)
    if cloud_W.ndim != 2 or cloud_W.shape[1] != 3:
        raise GraspError(f"cloud_W must be (N, 3) points, got shape {cloud_W.shape}")
    if len(cloud_W) == 0:
        raise GraspError("cloud_W is empty: there is nothing to grasp (check the crop and the depth image)")
    bad = ~np.all(np.isfinite(cloud_W), axis=1)
    if np.any(bad):
        raise GraspError(
            f"cloud_W has {bad.sum()} non-finite points; drop invalid depth pixels first "
            "(ram_drake.geometry.valid_depth_mask)"
        )
    if normals_W is None:
        return cloud_W, None
    normals_W = np.asarray(normals_W, dtype=float)
    if normals_W.shape != cloud_W.shape:
        raise GraspError(f"normals_W must match cloud_W's shape {cloud_W.shape}, got {normals_W.shape}")
    norms = np.linalg.norm(normals_W, axis=1)
    if not np.all(np.isfinite(norms) & (norms > 1e-9)):
        raise GraspError("normals_W has zero or non-finite normals; pass unit outward normals or None")
    return cloud_W, normals_W / norms[:, None]


class GraspCloud:
    """A cloud prepared for sampling: validated, cropped, voxelised, with KD-trees and normals.

    Build it once and sample from it several times (e.g. in widening shells around a contact).
    Normals are given, or estimated only where the samplers need them (seeds and opposite contacts)
    by ram_drake.geometry.estimate_normals (normal_radius, normal_max_nn), oriented towards
    viewpoint_W. The hand body's collision check runs on a coarser copy of
    the cloud (collision_voxel_size); fingers, pads and contacts use the fine one.
    """

    def __init__(
        self,
        cloud_W: np.ndarray,
        normals_W: np.ndarray | None = None,
        viewpoint_W: np.ndarray | None = None,
        config: GraspSamplerConfig | None = None,
        p_WC: np.ndarray | None = None,
        radius: float | None = None,
    ):
        """p_WC, radius: keep only points within radius (m) of p_WC (radius default: the sampler's
        contact_radius plus the hand's reach)."""
        self.config = config = config or GraspSamplerConfig()
        cloud_W, normals_W = _validated_cloud(cloud_W, normals_W)
        if normals_W is None and viewpoint_W is None:
            raise GraspError(
                "pass normals_W, or viewpoint_W (the camera position in W) so that normals can "
                "be estimated and oriented outwards"
            )
        if p_WC is not None:
            p_WC = np.asarray(p_WC, dtype=float).reshape(3)
            reach = radius if radius is not None else config.contact_radius + HAND_REACH
            near = np.linalg.norm(cloud_W - p_WC, axis=1) <= reach
            if not np.any(near):
                raise GraspError(
                    f"no cloud point lies within {reach:.3f} m of the contact point "
                    f"{np.round(p_WC, 3)}; is the contact in the cloud's frame?"
                )
            cloud_W = cloud_W[near]
            normals_W = None if normals_W is None else normals_W[near]
        if config.voxel_size > 0:
            cloud_W, normals_W = voxel_downsample(cloud_W, normals_W, config.voxel_size)
        self.points = cloud_W
        self.tree = cKDTree(cloud_W)
        self.viewpoint_W = None if viewpoint_W is None else np.asarray(viewpoint_W, dtype=float)
        self._normals = normals_W if normals_W is not None else np.full_like(cloud_W, np.nan)
        coarse = config.collision_voxel_size
        self.collision_points = voxel_downsample(cloud_W, None, coarse)[0] if coarse > 0 else cloud_W

    def __len__(self) -> int:
        return len(self.points)

    def normals(self, indices: np.ndarray) -> np.ndarray:
        """Unit outward normals (len(indices), 3) of the points at `indices`, estimated once each."""
        indices = np.asarray(indices, dtype=int)
        missing = np.unique(indices[np.isnan(self._normals[indices, 0])])
        if len(missing):
            config = self.config
            self._normals[missing] = estimate_normals(
                self.points, self.viewpoint_W, config.normal_radius, config.normal_max_nn, missing, self.tree
            )
        return self._normals[indices]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (broadcast), without np.cross's per-call overhead (it runs per seed)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _directions_about(axis: np.ndarray, preferred: np.ndarray, span: float, count: int) -> np.ndarray:
    """`count` unit vectors perpendicular to axis, spread over `span` rad, the first closest to preferred."""
    v0 = preferred - (preferred @ axis) * axis
    if np.linalg.norm(v0) < 1e-6:  # preferred is along the axis: start anywhere
        v0 = _cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    v0 /= np.linalg.norm(v0)
    v1 = _cross(axis, v0)
    angles = span * np.arange(count) / count
    return np.cos(angles)[:, None] * v0 + np.sin(angles)[:, None] * v1


def rank_grasps(candidates: list[GraspCandidate], distance_resolution: float) -> list[GraspCandidate]:
    """Best first: by TCP distance to the contact point in bins of distance_resolution (m), then score.

    RAM's authors take the grasp closest to the contact point; binning lets the score decide among
    grasps about equally close. Candidates without a contact point are ranked by score alone.
    """
    if any(c.distance_to_contact is None for c in candidates):
        return sorted(candidates, key=lambda c: -c.score)
    return sorted(candidates, key=lambda c: (int(c.distance_to_contact // distance_resolution), -c.score))


@dataclass(frozen=True)
class _HandPoses:
    """Poses proposed from one seed, before the collision check: rotations (P, 3, 3), TCPs (P, 3),
    widths (P,), antipodality (P,), contacts (P, 3) each."""

    R_WG: np.ndarray
    p_WG: np.ndarray
    width: np.ndarray
    antipodality: np.ndarray
    p_WA: np.ndarray
    p_WB: np.ndarray


def _antipodal_poses(
    i: int, cloud: GraspCloud, preferred_at: Callable[[np.ndarray], np.ndarray], config: GraspSamplerConfig
) -> _HandPoses | str:
    """Poses closing along seed i's normal onto an opposite surface in its friction cone, or why none.

    The fingers close along the seed's normal line, so only the opposite contact's normal is tested
    against the cone.
    """
    p_A, n_A = cloud.points[i], cloud.normals([i])[0]
    opening = config.approach_opening
    neighbours = np.array(cloud.tree.query_ball_point(p_A, opening + config.line_radius), dtype=int)
    offsets = cloud.points[neighbours] - p_A
    along = offsets @ -n_A
    across = np.linalg.norm(offsets + along[:, None] * n_A, axis=1)
    on_line = np.flatnonzero((along > config.min_width) & (along <= opening) & (across <= config.line_radius))
    if len(on_line) == 0:
        return "width"
    cos_cone = np.cos(np.arctan(config.friction_coefficient))
    cos_B = cloud.normals(neighbours[on_line]) @ -n_A
    antipodal = np.flatnonzero(cos_B >= cos_cone)
    if len(antipodal) == 0:
        return "antipodal"
    best = antipodal[np.argmax(along[on_line[antipodal]])]  # the outermost surface
    width = float(along[on_line[best]])
    y_G = -n_A
    p_WG = p_A + 0.5 * width * y_G
    z_G = _directions_about(y_G, preferred_at(p_WG), 2 * np.pi, config.num_rotations)
    R_WG = np.stack([_cross(y_G, z_G), np.broadcast_to(y_G, z_G.shape), z_G], axis=2)
    count = len(z_G)
    return _HandPoses(
        R_WG,
        np.tile(p_WG, (count, 1)),
        np.full(count, width),
        np.full(count, (cos_B[best] - cos_cone) / (1.0 - cos_cone)),
        np.tile(p_A, (count, 1)),
        np.tile(cloud.points[neighbours[on_line[best]]], (count, 1)),
    )


def _enclosing_poses(
    i: int, cloud: GraspCloud, preferred_at: Callable[[np.ndarray], np.ndarray], config: GraspSamplerConfig
) -> _HandPoses | str:
    """Poses approaching seed i along -n, closing across whatever lies between the pads.

    The closing directions start across the local surface's long axis (the principal axis of the
    points in the pads' depth band, seen along z_G) and turn about z_G; the caller keeps only the
    collision-free poses across the part's narrowest extent. (preferred_at is unused: the approach
    is fixed by the normal.)
    """
    z_G = -cloud.normals([i])[0]
    p_entry = cloud.points[i] + 0.5 * FINGER_PAD_LENGTH * z_G
    nearby = cloud.points[cloud.tree.query_ball_point(p_entry, config.approach_opening)]
    offsets = nearby - p_entry
    depth = np.abs(offsets @ z_G)
    band = offsets[depth <= FINGER_PAD_LENGTH / 2]
    # Every pose turns about z_G through p_entry, so only points in the pads' depth band can lie
    # between the pads or where the fingertips land (the checks below are on the exact frames).
    nearby = nearby[depth <= FINGER_PAD_LENGTH / 2 + 1e-9]
    if len(band) < config.min_points_between_pads:
        return "support"  # too little surface in the pads' depth band to close on
    in_plane = band - np.outer(band @ z_G, z_G)
    in_plane -= in_plane.mean(axis=0)
    long_axis = np.linalg.eigh(in_plane.T @ in_plane)[1][:, -1]
    half_span = np.pi  # the hand is symmetric: y_G and -y_G give the same grasp
    y_G = _directions_about(z_G, _cross(z_G, long_axis), half_span, config.num_rotations)
    R_WG = np.stack([_cross(y_G, z_G), y_G, np.broadcast_to(z_G, y_G.shape)], axis=2)  # (P, 3, 3)
    p_G = _in_hand_frames(nearby, _HandPoses(R_WG, np.tile(p_entry, (len(R_WG), 1)), *[None] * 4))
    between = (
        (np.abs(p_G[..., 0]) <= FINGER_PAD_WIDTH / 2)
        & (np.abs(p_G[..., 2]) <= FINGER_PAD_LENGTH / 2)
        & (np.abs(p_G[..., 1]) < config.approach_opening / 2)
    )
    supported = between.sum(axis=1) >= config.min_points_between_pads
    if not supported.any():
        return "support"
    y_lowest = np.where(between, p_G[..., 1], np.inf)
    y_highest = np.where(between, p_G[..., 1], -np.inf)
    y_lowest[~supported] = y_highest[~supported] = 0.0
    low, high = y_lowest.argmin(axis=1), y_highest.argmax(axis=1)
    rows = np.arange(len(low))
    y_low, y_high = y_lowest[rows, low], y_highest[rows, high]
    # A quick, exact part of the collision check: nothing may lie where the open fingertips land
    # (a flat front fails here, before the whole hand is checked).
    y_tip = np.abs(p_G[..., 1] - 0.5 * (y_high + y_low)[:, None])
    tips = (
        (np.abs(p_G[..., 0]) <= FINGER_PAD_WIDTH / 2)
        & (np.abs(p_G[..., 2]) <= FINGER_PAD_LENGTH / 2)
        & (y_tip >= config.approach_opening / 2)
        & (y_tip <= config.approach_opening / 2 + FINGER_PAD_THICKNESS)
    )
    keep = supported & (tips.sum(axis=1) <= config.max_collision_points)
    if not keep.any():
        return "collision"
    return _HandPoses(
        R_WG[keep],
        p_entry + 0.5 * (y_high + y_low)[keep, None] * y_G[keep],
        (y_high - y_low)[keep],
        np.zeros(int(keep.sum())),
        nearby[low[keep]],
        nearby[high[keep]],
    )


# A seed's TCP lies within SEED_TO_TCP of the seed (half the opening, plus half a pad length for
# enclosing grasps).
SEED_TO_TCP = float(np.hypot(HAND_OPENING_MAX / 2, FINGER_PAD_LENGTH / 2))


def _pad_reach(config: GraspSamplerConfig) -> float:
    """How far from the TCP the pads and the fingers' closing path reach."""
    return float(
        np.linalg.norm([FINGER_PAD_WIDTH / 2, config.approach_opening / 2, FINGER_LENGTH - FINGERTIP_Z])
    )


def _hand_body_reach(config: GraspSamplerConfig) -> float:
    """How far from the TCP the hand body and the fingers, swept along the approach, reach."""
    return float(
        np.linalg.norm(
            [
                HAND_BODY_SIZE[0] / 2,
                HAND_BODY_SIZE[1] / 2,
                FINGER_LENGTH - FINGERTIP_Z + HAND_BODY_SIZE[2] + config.approach_distance,
            ]
        )
    )


def _in_hand_frames(points_W: np.ndarray, poses: _HandPoses) -> np.ndarray:
    """(P, M, 3): the points (M, 3) in each pose's gripper frame G, by one matrix product."""
    count = len(poses.R_WG)
    rotated = points_W @ poses.R_WG.transpose(1, 0, 2).reshape(3, 3 * count)  # (M, 3P): p_W @ R_WG
    offsets = np.einsum("pj,pjk->pk", poses.p_WG, poses.R_WG)  # p_WG @ R_WG per pose
    return rotated.reshape(len(points_W), count, 3).transpose(1, 0, 2) - offsets[:, None]


def _pose_coverage(
    poses: _HandPoses, near: np.ndarray, coarse: np.ndarray, config: GraspSamplerConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Pad coverage in [0, 1] of each pose, and why a pose fails ("" if it does not).

    near: the fine cloud's points near the seed (M, 3), for the pads and the closing path; coarse:
    the collision cloud's (M', 3), for the fingers and the hand body swept along the approach.
    Fails ("collision") when more than max_collision_points lie inside the open fingers or the hand
    body (both swept back along z_G by approach_distance), or in the fingers' closing path beyond
    the contacts; fails ("support") when too few points lie between the pads.
    """
    half_opening = config.approach_opening / 2
    c_G = _in_hand_frames(coarse, poses)
    x, y, z = np.abs(c_G[..., 0]), np.abs(c_G[..., 1]), c_G[..., 2]
    fingers = (
        (x <= FINGER_PAD_WIDTH / 2)
        & (y >= half_opening)
        & (y <= half_opening + FINGER_PAD_THICKNESS)
        & (z >= HAND_FRONT_Z - config.approach_distance)
        & (z <= FINGERTIP_Z)
    )
    hand = (
        (x <= HAND_BODY_SIZE[0] / 2)
        & (y <= HAND_BODY_SIZE[1] / 2)
        & (z <= HAND_FRONT_Z)
        & (z >= HAND_FRONT_Z - HAND_BODY_SIZE[2] - config.approach_distance)
    )
    collisions = (fingers | hand).sum(axis=1)
    reason = np.where(collisions > config.max_collision_points, "collision", "")
    coverage = np.zeros(len(reason))
    free = np.flatnonzero(reason == "")
    if len(free) == 0:
        return coverage, reason
    poses = _HandPoses(poses.R_WG[free], poses.p_WG[free], poses.width[free], *[None] * 3)
    p_G = _in_hand_frames(near, poses)
    x, y, z = np.abs(p_G[..., 0]), np.abs(p_G[..., 1]), p_G[..., 2]
    in_finger_x = x <= FINGER_PAD_WIDTH / 2
    beyond_contacts = y > poses.width[:, None] / 2 + config.closing_tolerance
    closing_path = (
        in_finger_x & beyond_contacts & (y < half_opening) & (z >= HAND_FRONT_Z) & (z <= FINGERTIP_Z)
    )
    between = in_finger_x & ~beyond_contacts & (np.abs(z) <= FINGER_PAD_LENGTH / 2)
    last = PAD_COVERAGE_CELLS - 1
    cell_x = np.clip(((p_G[..., 0] / FINGER_PAD_WIDTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    cell_z = np.clip(((z / FINGER_PAD_LENGTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    cells = np.zeros((len(free), PAD_COVERAGE_CELLS**2), dtype=bool)
    pose_index, point_index = np.nonzero(between)
    cells[pose_index, (cell_x * PAD_COVERAGE_CELLS + cell_z)[pose_index, point_index]] = True
    coverage[free] = cells.sum(axis=1) / PAD_COVERAGE_CELLS**2
    reason[free] = np.where(
        closing_path.sum(axis=1) > config.max_collision_points,
        "collision",
        np.where(between.sum(axis=1) < config.min_points_between_pads, "support", ""),
    )
    return coverage, reason


def _within(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """The points (M, 3) within radius of centre."""
    offsets = points - centre
    return points[np.einsum("ij,ij->i", offsets, offsets) <= radius**2]


def _near_any(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """The points that may lie within radius of some centre: those within radius of the centres'
    bounding ball. Per-seed queries on this crop cost less than a k-d tree's Python index lists."""
    middle = 0.5 * (centres.min(axis=0) + centres.max(axis=0))
    return _within(points, middle, radius + float(np.linalg.norm(centres - middle, axis=1).max()))


REJECTIONS = ("width", "antipodal", "far", "wider", "collision", "support")


def _sample(
    kinds: tuple[str, ...],
    cloud: GraspCloud,
    rng: np.random.Generator,
    p_WC: np.ndarray | None,
    preferred_approach_W: np.ndarray | None,
    config: GraspSamplerConfig,
    shell: tuple[float, float] | None,
) -> dict[str, list[GraspCandidate] | str]:
    """Candidates of each kind (or why none survived), from seeds in `shell` (inner, outer radius
    about p_WC; default (0, contact_radius))."""
    seed_pool = np.arange(len(cloud))
    if p_WC is not None:
        inner, outer = shell or (0.0, config.contact_radius)
        distance = np.linalg.norm(cloud.points - p_WC, axis=1)
        seed_pool = seed_pool[(distance >= inner) & (distance <= outer)]
        if len(seed_pool) == 0:
            raise GraspError(
                f"no cloud point lies between {inner:.3f} and {outer:.3f} m of the contact "
                f"point {np.round(p_WC, 3)}"
            )
    seeds = rng.choice(seed_pool, size=min(config.num_seeds, len(seed_pool)), replace=False)
    max_distance = outer if p_WC is not None else None
    cloud.normals(seeds)  # estimated in one batch

    def preferred_at(p_WG: np.ndarray) -> np.ndarray:
        if preferred_approach_W is not None:
            preferred = np.asarray(preferred_approach_W, dtype=float)
        elif cloud.viewpoint_W is not None:
            preferred = p_WG - cloud.viewpoint_W  # the camera ray
        else:
            preferred = np.array([0.0, 0.0, -1.0])
        return preferred / np.linalg.norm(preferred)

    propose = {"antipodal": _antipodal_poses, "enclosing": _enclosing_poses}
    rejected = {kind: dict.fromkeys(REJECTIONS, 0) for kind in kinds}
    candidates: dict[str, list[GraspCandidate]] = {kind: [] for kind in kinds}
    weights = config.antipodal_weight + config.coverage_weight + config.alignment_weight
    pad_reach = SEED_TO_TCP + _pad_reach(config)
    body_reach = SEED_TO_TCP + _hand_body_reach(config)
    pad_points = _near_any(cloud.points, cloud.points[seeds], pad_reach)
    body_points = _near_any(cloud.collision_points, cloud.points[seeds], body_reach)
    for i in seeds:
        near = coarse = None
        for kind in kinds:
            poses = propose[kind](i, cloud, preferred_at, config)
            if isinstance(poses, str):
                rejected[kind][poses] += 1
                continue
            if near is None:
                near = _within(pad_points, cloud.points[i], pad_reach)
                coarse = _within(body_points, cloud.points[i], body_reach)
            coverage, reason = _pose_coverage(poses, near, coarse, config)
            for why in ("collision", "support"):
                rejected[kind][why] += int(np.sum(reason == why))
            keep = reason == ""
            if kind == "enclosing" and keep.any():
                # Close across the part's narrowest extent: a handle across the bar, not obliquely along it.
                wider = keep & (poses.width > poses.width[keep].min() + config.closing_tolerance)
                rejected[kind]["wider"] += int(wider.sum())
                keep &= ~wider
            for k in np.flatnonzero(keep):
                R_WG, p_WG = poses.R_WG[k], poses.p_WG[k]
                distance_to_contact = None if p_WC is None else float(np.linalg.norm(p_WG - p_WC))
                if distance_to_contact is not None and distance_to_contact > max_distance:
                    rejected[kind]["far"] += 1
                    continue
                alignment = 0.5 * (1.0 + float(R_WG[:, 2] @ preferred_at(p_WG)))
                score = (
                    config.antipodal_weight * poses.antipodality[k]
                    + config.coverage_weight * coverage[k]
                    + config.alignment_weight * alignment
                ) / weights
                X_WG = np.eye(4)
                X_WG[:3, :3], X_WG[:3, 3] = R_WG, p_WG
                candidates[kind].append(
                    GraspCandidate(
                        X_WG,
                        float(poses.width[k]),
                        float(score),
                        distance_to_contact,
                        poses.p_WA[k].copy(),
                        poses.p_WB[k].copy(),
                        kind,
                    )
                )
    reasons = {
        "width": f"seeds found no opposite surface within the {config.approach_opening:.3f} m opening",
        "antipodal": f"seeds found none inside the friction cone (mu {config.friction_coefficient})",
        "far": "hand poses were centred too far from the contact point",
        "wider": "collision-free hand poses closed wider than their seed's narrowest one",
        "collision": "hand poses collided with the cloud",
        "support": f"hand poses held fewer than {config.min_points_between_pads} points between the pads",
    }
    results: dict[str, list[GraspCandidate] | str] = {}
    for kind in kinds:
        if candidates[kind]:
            results[kind] = candidates[kind]
            continue
        counted = "; ".join(
            f"{rejected[kind][key]} {text}" for key, text in reasons.items() if rejected[kind][key]
        )
        results[kind] = f"no {kind} grasp survived from {len(seeds)} seeds: {counted}"
    return results


def sample_grasp_cloud(
    cloud: GraspCloud,
    rng: np.random.Generator,
    p_WC: np.ndarray | None = None,
    preferred_approach_W: np.ndarray | None = None,
    kinds: tuple[str, ...] = ("antipodal", "enclosing"),
    shell: tuple[float, float] | None = None,
) -> list[GraspCandidate]:
    """Candidates of the given kinds on a prepared cloud, ranked as one list (see sample_grasps).

    shell: (inner, outer) radius (m) about p_WC that seeds are drawn from; default
    (0, config.contact_radius). Candidates' TCPs lie within the outer radius of p_WC.
    Raises GraspError, with every kind's reasons, only when no kind finds a candidate.
    """
    if p_WC is not None:
        p_WC = np.asarray(p_WC, dtype=float).reshape(3)
    results = _sample(kinds, cloud, rng, p_WC, preferred_approach_W, cloud.config, shell)
    candidates = [c for result in results.values() if not isinstance(result, str) for c in result]
    if not candidates:
        raise GraspError(" / ".join(results.values()))
    return rank_grasps(candidates, cloud.config.distance_resolution)


def _sample_grasps(
    kind: str,
    cloud_W: np.ndarray,
    rng: np.random.Generator,
    normals_W: np.ndarray | None,
    viewpoint_W: np.ndarray | None,
    p_WC: np.ndarray | None,
    preferred_approach_W: np.ndarray | None,
    config: GraspSamplerConfig | None,
) -> list[GraspCandidate]:
    kinds = ("antipodal", "enclosing") if kind == "both" else (kind,)
    cloud = GraspCloud(cloud_W, normals_W, viewpoint_W, config, p_WC)
    return sample_grasp_cloud(cloud, rng, p_WC, preferred_approach_W, kinds)


def sample_antipodal_grasps(
    cloud_W: np.ndarray,
    rng: np.random.Generator,
    normals_W: np.ndarray | None = None,
    viewpoint_W: np.ndarray | None = None,
    p_WC: np.ndarray | None = None,
    preferred_approach_W: np.ndarray | None = None,
    config: GraspSamplerConfig | None = None,
) -> list[GraspCandidate]:
    """Antipodal grasp candidates on cloud_W (N, 3), best first; both contact surfaces must be seen.

    normals_W: unit outward normals (N, 3); if None they are estimated (geometry.estimate_normals), oriented
    towards viewpoint_W (the camera position in W), which is then required. p_WC: the requested
    contact point; candidates are kept within config.contact_radius of it and ranked by distance.
    preferred_approach_W: the approach direction to favour; default the camera ray through the grasp
    when viewpoint_W is given, else straight down (-z_W).
    Raises GraspError for an unusable cloud or when no candidate survives, counting the reasons.
    """
    return _sample_grasps(
        "antipodal", cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W, config
    )


def sample_enclosing_grasps(
    cloud_W: np.ndarray,
    rng: np.random.Generator,
    normals_W: np.ndarray | None = None,
    viewpoint_W: np.ndarray | None = None,
    p_WC: np.ndarray | None = None,
    preferred_approach_W: np.ndarray | None = None,
    config: GraspSamplerConfig | None = None,
) -> list[GraspCandidate]:
    """Enclosing grasp candidates on cloud_W (N, 3), best first, for single views.

    The fingers close across what lies between the pads; the unseen far side of the grasped part is
    assumed free (nothing there can be checked). Arguments, ranking and errors as for
    sample_antipodal_grasps; the antipodality term of the score is 0 (unknown).
    """
    return _sample_grasps(
        "enclosing", cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W, config
    )


def sample_grasps(
    cloud_W: np.ndarray,
    rng: np.random.Generator,
    normals_W: np.ndarray | None = None,
    viewpoint_W: np.ndarray | None = None,
    p_WC: np.ndarray | None = None,
    preferred_approach_W: np.ndarray | None = None,
    config: GraspSamplerConfig | None = None,
) -> list[GraspCandidate]:
    """Antipodal and enclosing candidates together, ranked as one list (arguments as for either).

    Both kinds are proposed from the same seeds. At equal distance to p_WC an antipodal grasp usually
    ranks first: its score adds antipodality. Raises GraspError, with both samplers' reasons, only
    when neither finds a candidate.
    """
    return _sample_grasps("both", cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W, config)
