"""Grasp candidates for the Franka Panda hand, sampled on a point cloud.

RAM executes an affordance by grasping near the lifted contact point c3D (the authors: among dense
grasp proposals, the one closest by position, within 0.05 m) and then moving along tau3D. This
module proposes those grasps. Seed points are drawn with a caller-seeded numpy Generator,
optionally within `contact_radius` of a requested contact point p_WC; each seed gives hand poses
in one of two ways:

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
along the approach by `approach_distance`), or in the fingers' closing path beyond the contacts,
or when fewer than `min_points_between_pads` points lie between the pads. Survivors are scored
(antipodality, pad coverage, approach alignment) and ranked: by distance of the TCP to p_WC (in
bins of `distance_resolution`), then by score.

Gripper frame G is Drake's / Franka's `panda_tcp` frame: origin midway between the fingertip pads,
z_G the approach direction (pointing out of the hand, towards the object), y_G the closing axis
(along the fingers' motion), x_G = y_G x z_G. Units: metres; poses X_WG are 4x4 in the cloud's
frame W.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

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
HAND_REACH = float(np.linalg.norm([HAND_BODY_SIZE[0] / 2, HAND_BODY_SIZE[1] / 2,
                                   FINGER_LENGTH + HAND_BODY_SIZE[2] + MAX_APPROACH_DISTANCE]))
PAD_COVERAGE_CELLS = 5  # the pad footprint is split into 5 x 5 cells to measure contact coverage


class GraspError(ValueError):
    """The cloud is unusable, or no grasp candidate survived (the message counts why)."""


@dataclass(frozen=True)
class GraspSamplerConfig:
    """Parameters of both samplers (lengths in metres)."""

    num_seeds: int = 300  # seed points tried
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
    normal_radius: float = 0.015  # open3d normal estimation: neighbourhood radius
    normal_max_nn: int = 30  # and at most this many neighbours
    antipodal_weight: float = 1.0
    coverage_weight: float = 0.5
    alignment_weight: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.approach_opening <= HAND_OPENING_MAX:
            raise GraspError(f"approach_opening must be in (0, {HAND_OPENING_MAX}] m, "
                             f"got {self.approach_opening}")
        if not 0 <= self.approach_distance <= MAX_APPROACH_DISTANCE:
            raise GraspError(f"approach_distance must be in [0, {MAX_APPROACH_DISTANCE}] m, "
                             f"got {self.approach_distance}")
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


def estimate_normals(cloud_W: np.ndarray, viewpoint_W: np.ndarray, radius: float = 0.015,
                     max_nn: int = 30) -> np.ndarray:
    """Unit normals (N, 3) by open3d's local plane fit, oriented towards the viewpoint (the camera)."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(cloud_W, dtype=float)))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    cloud.orient_normals_towards_camera_location(np.asarray(viewpoint_W, dtype=float))
    return np.asarray(cloud.normals)


def voxel_downsample(cloud_W: np.ndarray, normals_W: np.ndarray | None,
                     voxel_size: float) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per occupied voxel (the mean of its points); normals averaged and renormalised."""
    keys = np.floor(cloud_W / voxel_size).astype(np.int64)
    _, voxel_of, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    voxel_of = voxel_of.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, voxel_of, cloud_W)
    points = sums / counts[:, None]
    if normals_W is None:
        return points, None
    normal_sums = np.zeros((len(counts), 3))
    np.add.at(normal_sums, voxel_of, normals_W)
    norms = np.linalg.norm(normal_sums, axis=1)
    keep = norms > 1e-9  # opposite normals in one voxel cancel: no usable normal there
    return points[keep], normal_sums[keep] / norms[keep, None]


def _validated_cloud(cloud_W: np.ndarray,
                     normals_W: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    cloud_W = np.asarray(cloud_W, dtype=float)
    if cloud_W.ndim != 2 or cloud_W.shape[1] != 3:
        raise GraspError(f"cloud_W must be (N, 3) points, got shape {cloud_W.shape}")
    if len(cloud_W) == 0:
        raise GraspError("cloud_W is empty: there is nothing to grasp (check the crop and the depth image)")
    bad = ~np.all(np.isfinite(cloud_W), axis=1)
    if np.any(bad):
        raise GraspError(f"cloud_W has {bad.sum()} non-finite points; drop invalid depth pixels first "
                         "(ram_drake.geometry.valid_depth_mask)")
    if normals_W is None:
        return cloud_W, None
    normals_W = np.asarray(normals_W, dtype=float)
    if normals_W.shape != cloud_W.shape:
        raise GraspError(f"normals_W must match cloud_W's shape {cloud_W.shape}, got {normals_W.shape}")
    norms = np.linalg.norm(normals_W, axis=1)
    if not np.all(np.isfinite(norms) & (norms > 1e-9)):
        raise GraspError("normals_W has zero or non-finite normals; pass unit outward normals or None")
    return cloud_W, normals_W / norms[:, None]


def _directions_about(axis: np.ndarray, preferred: np.ndarray, span: float, count: int) -> np.ndarray:
    """`count` unit vectors perpendicular to axis, spread over `span` rad, the first closest to preferred."""
    v0 = preferred - (preferred @ axis) * axis
    if np.linalg.norm(v0) < 1e-6:  # preferred is along the axis: start anywhere
        v0 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    v0 /= np.linalg.norm(v0)
    v1 = np.cross(axis, v0)
    angles = span * np.arange(count) / count
    return np.cos(angles)[:, None] * v0 + np.sin(angles)[:, None] * v1


def _pad_coverage(x: np.ndarray, z: np.ndarray) -> float:
    """Fraction of the pad footprint's cells (x_G, z_G) that hold at least one point."""
    last = PAD_COVERAGE_CELLS - 1
    cell_x = np.clip(((x / FINGER_PAD_WIDTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    cell_z = np.clip(((z / FINGER_PAD_LENGTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    return len(set(zip(cell_x.tolist(), cell_z.tolist(), strict=True))) / PAD_COVERAGE_CELLS**2


def rank_grasps(candidates: list[GraspCandidate], distance_resolution: float) -> list[GraspCandidate]:
    """Best first: by TCP distance to the contact point in bins of distance_resolution (m), then score.

    RAM's authors take the grasp closest to the contact point; binning lets the score decide among
    grasps about equally close. Candidates without a contact point are ranked by score alone.
    """
    if any(c.distance_to_contact is None for c in candidates):
        return sorted(candidates, key=lambda c: -c.score)
    return sorted(candidates, key=lambda c: (int(c.distance_to_contact // distance_resolution), -c.score))


@dataclass(frozen=True)
class _HandPose:
    """A proposed pose before the collision check: rotation, TCP, width, antipodality, contacts."""

    R_WG: np.ndarray
    p_WG: np.ndarray
    width: float
    antipodality: float
    p_WA: np.ndarray
    p_WB: np.ndarray


def _antipodal_poses(i: int, cloud_W: np.ndarray, normals_W: np.ndarray, tree: cKDTree,
                     preferred_at: Callable[[np.ndarray], np.ndarray], config: GraspSamplerConfig,
                     ) -> Iterator[_HandPose | str]:
    """Poses closing along seed i's normal onto an opposite surface in its friction cone, or why none.

    The fingers close along the seed's normal line, so only the opposite contact's normal is tested
    against the cone.
    """
    p_A, n_A = cloud_W[i], normals_W[i]
    opening = config.approach_opening
    neighbours = np.array(tree.query_ball_point(p_A, opening + config.line_radius), dtype=int)
    offsets = cloud_W[neighbours] - p_A
    along = offsets @ -n_A
    across = np.linalg.norm(offsets + along[:, None] * n_A, axis=1)
    on_line = np.flatnonzero((along > config.min_width) & (along <= opening) & (across <= config.line_radius))
    if len(on_line) == 0:
        yield "width"
        return
    cos_cone = np.cos(np.arctan(config.friction_coefficient))
    cos_B = normals_W[neighbours[on_line]] @ -n_A
    antipodal = np.flatnonzero(cos_B >= cos_cone)
    if len(antipodal) == 0:
        yield "antipodal"
        return
    best = antipodal[np.argmax(along[on_line[antipodal]])]  # the outermost surface
    width = float(along[on_line[best]])
    y_G = -n_A
    p_WG = p_A + 0.5 * width * y_G
    antipodality = float((cos_B[best] - cos_cone) / (1.0 - cos_cone))
    for z_G in _directions_about(y_G, preferred_at(p_WG), 2 * np.pi, config.num_rotations):
        yield _HandPose(np.column_stack([np.cross(y_G, z_G), y_G, z_G]), p_WG, width, antipodality, p_A,
                        cloud_W[neighbours[on_line[best]]])


def _enclosing_poses(i: int, cloud_W: np.ndarray, normals_W: np.ndarray, tree: cKDTree,
                     preferred_at: Callable[[np.ndarray], np.ndarray], config: GraspSamplerConfig,
                     ) -> Iterator[_HandPose | str]:
    """Poses approaching seed i along -n, closing across whatever lies between the pads.

    The closing directions start across the local surface's long axis (the principal axis of the
    points in the pads' depth band, seen along z_G) and turn about z_G; the caller keeps only the
    collision-free poses across the part's narrowest extent. (preferred_at is unused: the approach
    is fixed by the normal.)
    """
    z_G = -normals_W[i]
    p_entry = cloud_W[i] + 0.5 * FINGER_PAD_LENGTH * z_G
    nearby = cloud_W[tree.query_ball_point(p_entry, config.approach_opening)]
    offsets = nearby - p_entry
    band = offsets[np.abs(offsets @ z_G) <= FINGER_PAD_LENGTH / 2]
    if len(band) < config.min_points_between_pads:
        yield "support"  # too little surface in the pads' depth band to close on
        return
    in_plane = band - np.outer(band @ z_G, z_G)
    in_plane -= in_plane.mean(axis=0)
    long_axis = np.linalg.eigh(in_plane.T @ in_plane)[1][:, -1]
    half_span = np.pi  # the hand is symmetric: y_G and -y_G give the same grasp
    for y_G in _directions_about(z_G, np.cross(z_G, long_axis), half_span, config.num_rotations):
        R_WG = np.column_stack([np.cross(y_G, z_G), y_G, z_G])
        p_G = (nearby - p_entry) @ R_WG
        between = ((np.abs(p_G[:, 0]) <= FINGER_PAD_WIDTH / 2) & (np.abs(p_G[:, 2]) <= FINGER_PAD_LENGTH / 2)
                   & (np.abs(p_G[:, 1]) < config.approach_opening / 2))
        if np.count_nonzero(between) < config.min_points_between_pads:
            yield "support"
            continue
        y_between = np.where(between, p_G[:, 1], np.nan)
        low, high = np.nanargmin(y_between), np.nanargmax(y_between)
        width = float(p_G[high, 1] - p_G[low, 1])
        p_WG = p_entry + 0.5 * (p_G[high, 1] + p_G[low, 1]) * y_G
        yield _HandPose(R_WG, p_WG, width, 0.0, nearby[low], nearby[high])


def _hand_pose_coverage(p_G: np.ndarray, width: float, config: GraspSamplerConfig) -> float | str:
    """Pad coverage in [0, 1] of a hand pose, given the nearby cloud in G (M, 3); or why it fails.

    Fails ("collision") when more than max_collision_points lie inside the open fingers or the hand
    body (both swept back along z_G by approach_distance), or in the fingers' closing path beyond
    the contacts; fails ("support") when too few points lie between the pads.
    """
    x, y, z = np.abs(p_G[:, 0]), np.abs(p_G[:, 1]), p_G[:, 2]
    half_opening = config.approach_opening / 2
    in_finger_x = x <= FINGER_PAD_WIDTH / 2
    fingers = (in_finger_x & (y >= half_opening) & (y <= half_opening + FINGER_PAD_THICKNESS)
               & (z >= HAND_FRONT_Z - config.approach_distance) & (z <= FINGERTIP_Z))
    hand = ((x <= HAND_BODY_SIZE[0] / 2) & (y <= HAND_BODY_SIZE[1] / 2) & (z <= HAND_FRONT_Z)
            & (z >= HAND_FRONT_Z - HAND_BODY_SIZE[2] - config.approach_distance))
    beyond_contacts = y > width / 2 + config.closing_tolerance
    closing_path = (in_finger_x & beyond_contacts & (y < half_opening)
                    & (z >= HAND_FRONT_Z) & (z <= FINGERTIP_Z))
    if np.count_nonzero(fingers | hand | closing_path) > config.max_collision_points:
        return "collision"
    between = in_finger_x & ~beyond_contacts & (np.abs(z) <= FINGER_PAD_LENGTH / 2)
    if np.count_nonzero(between) < config.min_points_between_pads:
        return "support"
    return _pad_coverage(p_G[between, 0], z[between])


def _prepared_cloud(cloud_W: np.ndarray, normals_W: np.ndarray | None, viewpoint_W: np.ndarray | None,
                    p_WC: np.ndarray | None, config: GraspSamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Validated, cropped around p_WC, downsampled, with unit outward normals."""
    cloud_W, normals_W = _validated_cloud(cloud_W, normals_W)
    if normals_W is None and viewpoint_W is None:
        raise GraspError("pass normals_W, or viewpoint_W (the camera position in W) so that normals can be "
                         "estimated and oriented outwards")
    if p_WC is not None:
        reach = config.contact_radius + HAND_REACH
        near = np.linalg.norm(cloud_W - p_WC, axis=1) <= reach
        if not np.any(near):
            raise GraspError(f"no cloud point lies within {reach:.3f} m of the contact point "
                             f"{np.round(p_WC, 3)}; is the contact in the cloud's frame?")
        cloud_W = cloud_W[near]
        normals_W = None if normals_W is None else normals_W[near]
    if config.voxel_size > 0:
        cloud_W, normals_W = voxel_downsample(cloud_W, normals_W, config.voxel_size)
    if normals_W is None:
        normals_W = estimate_normals(cloud_W, viewpoint_W, config.normal_radius, config.normal_max_nn)
    return cloud_W, normals_W


def _sample_grasps(kind: str, cloud_W: np.ndarray, rng: np.random.Generator, normals_W: np.ndarray | None,
                   viewpoint_W: np.ndarray | None, p_WC: np.ndarray | None,
                   preferred_approach_W: np.ndarray | None, config: GraspSamplerConfig | None,
                   ) -> list[GraspCandidate]:
    config = config or GraspSamplerConfig()
    if p_WC is not None:
        p_WC = np.asarray(p_WC, dtype=float).reshape(3)
    cloud_W, normals_W = _prepared_cloud(cloud_W, normals_W, viewpoint_W, p_WC, config)
    seed_pool = np.arange(len(cloud_W))
    if p_WC is not None:
        seed_pool = seed_pool[np.linalg.norm(cloud_W - p_WC, axis=1) <= config.contact_radius]
        if len(seed_pool) == 0:
            raise GraspError(f"no cloud point lies within contact_radius {config.contact_radius} m of the "
                             f"contact point {np.round(p_WC, 3)}")
    seeds = rng.choice(seed_pool, size=min(config.num_seeds, len(seed_pool)), replace=False)

    def preferred_at(p_WG: np.ndarray) -> np.ndarray:
        if preferred_approach_W is not None:
            preferred = np.asarray(preferred_approach_W, dtype=float)
        elif viewpoint_W is not None:
            preferred = p_WG - np.asarray(viewpoint_W, dtype=float)  # the camera ray
        else:
            preferred = np.array([0.0, 0.0, -1.0])
        return preferred / np.linalg.norm(preferred)

    propose = _antipodal_poses if kind == "antipodal" else _enclosing_poses
    tree = cKDTree(cloud_W)
    rejected = dict.fromkeys(("width", "antipodal", "far", "wider", "collision", "support"), 0)
    weights = config.antipodal_weight + config.coverage_weight + config.alignment_weight
    candidates = []
    for i in seeds:
        # Every hand point of every pose of this seed lies within this ball.
        local = cloud_W[tree.query_ball_point(cloud_W[i], HAND_REACH + config.approach_opening)]
        survivors = []
        for pose in propose(i, cloud_W, normals_W, tree, preferred_at, config):
            if isinstance(pose, str):
                rejected[pose] += 1
                continue
            coverage = _hand_pose_coverage((local - pose.p_WG) @ pose.R_WG, pose.width, config)
            if isinstance(coverage, str):
                rejected[coverage] += 1
                continue
            survivors.append((pose, coverage))
        if kind == "enclosing" and survivors:
            # Close across the part's narrowest extent: a handle across the bar, not obliquely along it.
            widest = min(pose.width for pose, _ in survivors) + config.closing_tolerance
            rejected["wider"] += sum(pose.width > widest for pose, _ in survivors)
            survivors = [(pose, coverage) for pose, coverage in survivors if pose.width <= widest]
        for pose, coverage in survivors:
            distance = None if p_WC is None else float(np.linalg.norm(pose.p_WG - p_WC))
            if distance is not None and distance > config.contact_radius:
                rejected["far"] += 1
                continue
            alignment = 0.5 * (1.0 + float(pose.R_WG[:, 2] @ preferred_at(pose.p_WG)))
            score = (config.antipodal_weight * pose.antipodality + config.coverage_weight * coverage
                     + config.alignment_weight * alignment) / weights
            X_WG = np.eye(4)
            X_WG[:3, :3], X_WG[:3, 3] = pose.R_WG, pose.p_WG
            candidates.append(GraspCandidate(X_WG, pose.width, float(score), distance, pose.p_WA.copy(),
                                             pose.p_WB.copy(), kind))
    if not candidates:
        reasons = {
            "width": f"seeds found no opposite surface within the {config.approach_opening:.3f} m opening",
            "antipodal": f"seeds found none inside the friction cone (mu {config.friction_coefficient})",
            "far": f"hand poses were centred more than {config.contact_radius} m from the contact point",
            "wider": "collision-free hand poses closed wider than their seed's narrowest one",
            "collision": "hand poses collided with the cloud",
            "support": f"hand poses held fewer than {config.min_points_between_pads} points between the pads",
        }
        counted = "; ".join(f"{rejected[key]} {text}" for key, text in reasons.items() if rejected[key])
        raise GraspError(f"no {kind} grasp survived from {len(seeds)} seeds: {counted}")
    return rank_grasps(candidates, config.distance_resolution)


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

    normals_W: unit outward normals (N, 3); if None they are estimated with open3d and oriented
    towards viewpoint_W (the camera position in W), which is then required. p_WC: the requested
    contact point; candidates are kept within config.contact_radius of it and ranked by distance.
    preferred_approach_W: the approach direction to favour; default the camera ray through the grasp
    when viewpoint_W is given, else straight down (-z_W).
    Raises GraspError for an unusable cloud or when no candidate survives, counting the reasons.
    """
    return _sample_grasps("antipodal", cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W,
                          config)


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
    return _sample_grasps("enclosing", cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W,
                          config)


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

    At equal distance to p_WC an antipodal grasp usually ranks first: its score adds antipodality.
    Raises GraspError, with both samplers' reasons, only when neither finds a candidate.
    """
    candidates, failures = [], []
    for sampler in (sample_antipodal_grasps, sample_enclosing_grasps):
        try:
            candidates += sampler(cloud_W, rng, normals_W, viewpoint_W, p_WC, preferred_approach_W, config)
        except GraspError as error:
            failures.append(str(error))
    if not candidates:
        raise GraspError(" / ".join(dict.fromkeys(failures)))  # a bad cloud fails both the same way
    return rank_grasps(candidates, (config or GraspSamplerConfig()).distance_resolution)
