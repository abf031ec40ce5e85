"""Antipodal grasp candidates for the Franka Panda hand, sampled on a point cloud.

RAM executes an affordance by grasping near the lifted contact point c3D (the authors: among dense
grasp proposals, the one closest by position, within 0.05 m) and then moving along tau3D. This
module proposes those grasps:

1. seed points are drawn (with a caller-seeded numpy Generator), optionally within
   `contact_radius` of a requested contact point p_WC;
2. from each seed, the opposite surface is searched along the seed's inward normal -n within the
   hand's opening (within `line_radius` of the normal line); the outermost such point whose normal
   lies inside the friction cone about the closing axis (half-angle atan(mu)) becomes the second
   contact, and -n the closing axis y_G;
3. the hand is turned about the closing axis to several approach directions z_G (starting from the
   one closest to the preferred approach), the TCP at the contacts' midpoint;
4. a pose is rejected when cloud points fall inside the open fingers or the hand body (swept back
   along the approach by `approach_distance`), or in the fingers' closing path beyond the contacts,
   or when fewer than `min_points_between_pads` points lie between the pads;
5. survivors are scored (antipodality, pad coverage, approach alignment) and ranked: by distance of
   the TCP to p_WC (in bins of `distance_resolution`), then by score.

Gripper frame G is Drake's / Franka's `panda_tcp` frame: origin midway between the fingertip pads,
z_G the approach direction (pointing out of the hand, towards the object), y_G the closing axis
(along the fingers' motion), x_G = y_G x z_G. Units: metres; poses X_WG are 4x4 in the cloud's
frame W.
"""

from __future__ import annotations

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
# Everything the hand occupies lies within this distance of the TCP (with a 0.1 m approach sweep).
HAND_REACH = float(np.linalg.norm([HAND_BODY_SIZE[0] / 2, HAND_BODY_SIZE[1] / 2,
                                   FINGER_LENGTH + HAND_BODY_SIZE[2] + 0.1]))
PAD_COVERAGE_CELLS = 5  # the pad footprint is split into 5 x 5 cells to measure contact coverage


class GraspError(ValueError):
    """The cloud is unusable, or no grasp candidate survived (the message counts why)."""


@dataclass(frozen=True)
class GraspSamplerConfig:
    """Parameters of the antipodal sampler (lengths in metres)."""

    num_seeds: int = 300  # seed points tried
    num_rotations: int = 8  # approach directions tried about each closing axis
    friction_coefficient: float = 0.7  # mu: the friction cone's half-angle is atan(mu)
    line_radius: float = 0.004  # how far from the seed's normal line the opposite contact may lie
    min_width: float = 0.003  # contacts closer than this are one surface, not two
    closing_tolerance: float = 0.004  # points this far beyond a contact along y_G are still contact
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
        if not 0 <= self.approach_distance <= 0.1:
            raise GraspError(f"approach_distance must be in [0, 0.1] m, got {self.approach_distance}")
        if self.num_seeds < 1 or self.num_rotations < 1 or self.friction_coefficient <= 0:
            raise GraspError("num_seeds and num_rotations must be >= 1 and friction_coefficient > 0")


@dataclass(frozen=True)
class GraspCandidate:
    """One hand pose: X_WG (4x4, panda_tcp frame: z approach, y closing axis), in the cloud's frame W.

    width: separation of the two contacts along y_G (m), what the fingers close to.
    p_WA, p_WB: the seed contact and the opposite one (the fingers touch at p_WA +/- width/2 y_G).
    score: in [0, 1], higher is better. distance_to_contact: TCP to p_WC (m), None without p_WC.
    """

    X_WG: np.ndarray
    width: float
    score: float
    distance_to_contact: float | None
    p_WA: np.ndarray
    p_WB: np.ndarray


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


def _approach_directions(y_G: np.ndarray, preferred_W: np.ndarray, count: int) -> np.ndarray:
    """`count` unit vectors perpendicular to y_G, evenly spaced, the first closest to preferred_W."""
    z0 = preferred_W - (preferred_W @ y_G) * y_G
    if np.linalg.norm(z0) < 1e-6:  # the preferred approach is along the closing axis: any start
        z0 = np.cross(y_G, [1.0, 0.0, 0.0] if abs(y_G[0]) < 0.9 else [0.0, 1.0, 0.0])
    z0 /= np.linalg.norm(z0)
    z1 = np.cross(y_G, z0)
    angles = 2 * np.pi * np.arange(count) / count
    return np.cos(angles)[:, None] * z0 + np.sin(angles)[:, None] * z1


def _pad_coverage(x: np.ndarray, z: np.ndarray) -> float:
    """Fraction of the pad footprint's cells (x_G, z_G) that hold at least one point."""
    last = PAD_COVERAGE_CELLS - 1
    cell_x = np.clip(((x / FINGER_PAD_WIDTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    cell_z = np.clip(((z / FINGER_PAD_LENGTH + 0.5) * PAD_COVERAGE_CELLS).astype(int), 0, last)
    return len(set(zip(cell_x.tolist(), cell_z.tolist(), strict=True))) / PAD_COVERAGE_CELLS**2


def _opposite_contact(p_A: np.ndarray, n_A: np.ndarray, cloud_W: np.ndarray, normals_W: np.ndarray,
                      tree: cKDTree, config: GraspSamplerConfig) -> tuple[int, float, float] | str:
    """(index of the opposite contact B, width along -n_A, antipodality in [0, 1]), or why there is none.

    The fingers close along the seed's normal line, so only B's normal is tested against the cone.
    """
    opening = config.approach_opening
    neighbours = np.array(tree.query_ball_point(p_A, opening + config.line_radius), dtype=int)
    offsets = cloud_W[neighbours] - p_A
    along = offsets @ -n_A
    across = np.linalg.norm(offsets + along[:, None] * n_A, axis=1)
    on_line = (along > config.min_width) & (along <= opening) & (across <= config.line_radius)
    if not np.any(on_line):
        return "width"
    cos_cone = np.cos(np.arctan(config.friction_coefficient))
    cos_B = normals_W[neighbours[on_line]] @ -n_A
    antipodal = np.flatnonzero(cos_B >= cos_cone)
    if len(antipodal) == 0:
        return "antipodal"
    best = antipodal[np.argmax(along[on_line][antipodal])]  # the outermost surface
    antipodality = (cos_B[best] - cos_cone) / (1.0 - cos_cone)
    return int(neighbours[on_line][best]), float(along[on_line][best]), float(antipodality)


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


def sample_antipodal_grasps(
    cloud_W: np.ndarray,
    rng: np.random.Generator,
    normals_W: np.ndarray | None = None,
    viewpoint_W: np.ndarray | None = None,
    p_WC: np.ndarray | None = None,
    preferred_approach_W: np.ndarray | None = None,
    config: GraspSamplerConfig | None = None,
) -> list[GraspCandidate]:
    """Grasp candidates on cloud_W (N, 3), best first.

    normals_W: unit outward normals (N, 3); if None they are estimated with open3d and oriented
    towards viewpoint_W (the camera position in W), which is then required. p_WC: the requested
    contact point; candidates are kept within config.contact_radius of it and ranked by distance.
    preferred_approach_W: the approach direction to favour; default the camera ray through the grasp
    when viewpoint_W is given, else straight down (-z_W).
    Raises GraspError for an unusable cloud or when no candidate survives.
    """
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

    tree = cKDTree(cloud_W)
    rejected = {"width": 0, "antipodal": 0, "far": 0, "collision": 0, "support": 0}
    candidates = []
    weights = config.antipodal_weight + config.coverage_weight + config.alignment_weight
    for i in seeds:
        p_A, n_A = cloud_W[i], normals_W[i]
        contact = _opposite_contact(p_A, n_A, cloud_W, normals_W, tree, config)
        if isinstance(contact, str):
            rejected[contact] += 1
            continue
        j, width, antipodality = contact
        y_G = -n_A
        p_WG = p_A + 0.5 * width * y_G
        if p_WC is not None and np.linalg.norm(p_WG - p_WC) > config.contact_radius:
            rejected["far"] += 1
            continue
        if preferred_approach_W is not None:
            preferred = np.asarray(preferred_approach_W, dtype=float)
        elif viewpoint_W is not None:
            preferred = p_WG - np.asarray(viewpoint_W, dtype=float)
        else:
            preferred = np.array([0.0, 0.0, -1.0])
        preferred = preferred / np.linalg.norm(preferred)
        local_W = cloud_W[tree.query_ball_point(p_WG, HAND_REACH)] - p_WG
        for z_G in _approach_directions(y_G, preferred, config.num_rotations):
            R_WG = np.column_stack([np.cross(y_G, z_G), y_G, z_G])
            coverage = _hand_pose_coverage(local_W @ R_WG, width, config)
            if isinstance(coverage, str):
                rejected[coverage] += 1
                continue
            alignment = 0.5 * (1.0 + float(z_G @ preferred))
            score = (config.antipodal_weight * antipodality + config.coverage_weight * coverage
                     + config.alignment_weight * alignment) / weights
            X_WG = np.eye(4)
            X_WG[:3, :3], X_WG[:3, 3] = R_WG, p_WG
            distance = None if p_WC is None else float(np.linalg.norm(p_WG - p_WC))
            candidates.append(GraspCandidate(X_WG, width, float(score), distance, p_A.copy(),
                                             cloud_W[j].copy()))

    if not candidates:
        raise GraspError(
            f"no grasp survived from {len(seeds)} seeds: {rejected['width']} found no opposite surface "
            f"within the {config.approach_opening:.3f} m opening, {rejected['antipodal']} none inside the "
            f"friction cone (mu {config.friction_coefficient}), {rejected['far']} were centred more than "
            f"{config.contact_radius} m from the contact point; of the hand poses, {rejected['collision']} "
            f"collided with the cloud and {rejected['support']} held fewer than "
            f"{config.min_points_between_pads} points between the pads"
        )
    if p_WC is None:
        return sorted(candidates, key=lambda c: -c.score)
    return sorted(candidates,
                  key=lambda c: (int(c.distance_to_contact // config.distance_resolution), -c.score))
