"""3D lifting: a 2D affordance (contact pixel, image direction) plus depth -> contact point and direction.

All 3D quantities are in the camera frame C (+x right, +y down, +z forward, metres).
1. Back-project the contact c2D with its depth (the nearest valid depth pixel within a radius when the
   contact's own depth is 0, NaN or inf) to c3D.
2. Crop the point cloud to a ball around c3D (0.2 m, shrunk up to 20 times until it holds a workable
   number of points), on a 1 cm voxel grid: real depth is quantised (~1 mm steps at 0.4 m), and 30
   neighbours of a raw 1280x720 cloud span ~3 mm, which gave 20-30 deg of normal noise on the GraspNet
   table; on the voxel grid the median error is 2.6 deg.
3. Estimate normals (open3d, hybrid search radius 0.1 m, 30 neighbours), oriented toward the camera.
4. k-means (K = 5, 10 k-means++ restarts: perception/kmeans.py, scikit-learn's KMeans computed
   without its per-call overhead) on the normals; the unit cluster centres and their negations are
   10 candidate directions. A push (config.surface_radius_m > 0) moves the surface it touches along that
   surface's normal: its clusters are those of the points within that radius of c3D only.
5. Optionally add the support's normal ("up": from the camera's known pose, or the plane of the
   support fitted to the depth around the object) to the candidates, and drop candidates pointing
   down into the support by more than max_descent_deg: a perspective image cannot tell a motion
   towards the camera from one downwards (camera0 looks down at the scene; both run down the image).
6. Project c3D and c3D + s n for each candidate with the real perspective camera and keep the candidate
   whose image direction makes the smallest angle with tau2D.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ram_drake.geometry import (
    CameraIntrinsics,
    back_project,
    estimate_normals,
    project_points,
    valid_depth_mask,
    voxel_downsample,
)
from ram_drake.perception.errors import DepthError, PerceptionError
from ram_drake.perception.kmeans import kmeans
from ram_drake.perception.transfer import Affordance2D

SUPPORT_MIN_POINTS = 30  # valid depth pixels off the object needed to fit the support plane


@dataclass(frozen=True)
class LiftingConfig:
    depth_search_radius_px: int = 10  # look this far for valid depth when the contact has none
    crop_radius_m: float = 0.2
    crop_shrink: float = 0.8  # radius factor per try while the crop holds too many points
    crop_tries: int = 20
    crop_min_points: int = 30
    crop_max_points: int = 6000
    voxel_size_m: float = 0.01  # 0: no voxel grid
    normal_radius_m: float = 0.1
    normal_max_nn: int = 30
    clusters: int = 5
    kmeans_fit_stride: int = 5  # fit KMeans on every n-th normal, then label all
    kmeans_inits: int = 10  # KMeans restarts (k-means++ seeds); the best of them is kept
    probe_length_m: float = 0.05  # s in the projection of c3D + s n
    # Measured as TransferConfig's defaults are (tau3D within 30 deg of the true motion, 130 scenes):
    # 81% with these defaults, 61% without the support's normal, 80% without the descent limit; the
    # up margin took the pickups from 40-50% to 70-100% (0: 65%, 15 deg: 72%, 30 deg: 81%).
    support_normal: bool = True  # add the support's normal (up) to the candidate directions
    # up wins when its image is within this angle (deg) of the best candidate's angle to tau2D: a
    # lift and a push away from a camera that looks down both run up the image (the expert's lifts
    # in memory drift 15-60 deg off the vertical, and their tau2D with them).
    up_margin_deg: float = 30.0
    max_descent_deg: float = 30.0  # drop candidates more than this below the horizontal (90: keep all)
    max_ascent_deg: float = 90.0  # drop candidates more than this above the horizontal (90: keep all)
    # > 0: the candidates are the normals (both senses) of the surface within this radius (m) of c3D
    # only (a push); 0: those of the whole crop (a grasp's motion need not follow a surface normal).
    surface_radius_m: float = 0.0
    support_inlier_m: float = 0.01  # plane-fit inlier distance when up is estimated from depth
    support_trials: int = 100


PUSH_MAX_ASCENT_DEG = 30.0  # a push to close runs within this of the horizontal
PUSH_SURFACE_RADIUS_M = 0.04  # m: a push moves the surface this close to c3D (4 voxels of the grid)


def lifting_for_contact(config: LiftingConfig, contact: str) -> LiftingConfig:
    """The lifting settings for the kind of contact the task needs ("grasp" or "push").

    A push shuts a door or a drawer across its support, never along the support's normal: for a push
    neither the normal nor a surface normal near it (the table's, around a contact low on a drawer
    front) is a candidate. Pushes away from a camera that looks down run up the image, as a lift
    does: with those candidates, closing drawers were lifted straight up (10/10 evaluation
    episodes, 2D directions 4-12 deg off, 3D 90 deg off). And a pushed door or drawer front moves
    along its own normal where it is pushed, so the candidates are the normals of the surface at the
    contact, in both senses (a thin door may be seen from its inner face, the push then comes from
    behind it): tau2D picks the sense. With every cluster of the 0.2 m crop, the cabinet's sides and
    the door's edge were chosen (memory split, close cabinet and microwave: directions 25-100 deg
    off in 6 of 10 episodes); into the visible surface only, 5 of 10 were reversed (175 deg)."""
    return (
        replace(
            config,
            support_normal=False,
            max_ascent_deg=PUSH_MAX_ASCENT_DEG,
            surface_radius_m=PUSH_SURFACE_RADIUS_M,
        )
        if contact == "push"
        else config
    )


@dataclass(frozen=True)
class Affordance3D:
    """The lifted affordance in the camera frame C."""

    contact_C: np.ndarray  # (3,) c3D, metres
    direction_C: np.ndarray  # (3,) unit tau3D
    contact_uv: np.ndarray  # (2,) the pixel whose depth gave c3D
    candidates_C: np.ndarray  # (M, 3) unit candidate directions (cluster centres, negations, up)
    usable: np.ndarray  # (M,) bool, the candidates within the descent and ascent limits
    angles: np.ndarray  # (M,) rad, image-space angle of each candidate to tau2D (pi: not usable)
    crop_radius_m: float
    crop_points: int


def nearest_valid_depth_pixel(
    depth: np.ndarray, uv: np.ndarray, radius_px: int, mask: np.ndarray | None = None
) -> tuple[int, int]:
    """(u, v) of the valid depth pixel nearest to uv within radius_px (on mask, when given), or
    DepthError."""
    height, width = depth.shape
    u0, v0 = int(round(float(uv[0]))), int(round(float(uv[1])))
    if not (0 <= u0 < width and 0 <= v0 < height):
        raise PerceptionError(
            f"contact ({uv[0]:.1f}, {uv[1]:.1f}) lies outside the {width}x{height} depth image"
        )
    usable = valid_depth_mask(depth) if mask is None else valid_depth_mask(depth) & np.asarray(mask, bool)
    if usable[v0, u0]:
        return u0, v0
    u_lo, u_hi = max(u0 - radius_px, 0), min(u0 + radius_px, width - 1)
    v_lo, v_hi = max(v0 - radius_px, 0), min(v0 + radius_px, height - 1)
    vv, uu = np.nonzero(usable[v_lo : v_hi + 1, u_lo : u_hi + 1])
    if len(uu) == 0:
        where = "" if mask is None else " on the object mask"
        raise DepthError(
            f"no valid depth (finite, > 0){where} within {radius_px} px of the contact ({u0}, {v0}); "
            "check the depth image or raise LiftingConfig.depth_search_radius_px"
        )
    d2 = (uu + u_lo - u0) ** 2 + (vv + v_lo - v0) ** 2
    within = d2 <= radius_px**2
    if not within.any():
        raise DepthError(f"no valid depth within {radius_px} px of the contact ({u0}, {v0})")
    best = np.argmin(np.where(within, d2, np.inf))
    return int(uu[best] + u_lo), int(vv[best] + v_lo)


def crop_cloud(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    p_C: np.ndarray,
    config: LiftingConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """Points (N, 3) of the depth image within a ball around p_C, and the ball's final radius."""
    radius = config.crop_radius_m
    # Only pixels whose ray can pass within the radius: a window around the projection of p_C.
    half = int(np.ceil(max(intrinsics.fx, intrinsics.fy) * radius / max(p_C[2] - radius, 0.05))) + 1
    ((u0, v0),) = project_points(intrinsics, p_C[None])
    u_lo, u_hi = max(int(u0) - half, 0), min(int(u0) + half, intrinsics.width - 1)
    v_lo, v_hi = max(int(v0) - half, 0), min(int(v0) + half, intrinsics.height - 1)
    window = depth[v_lo : v_hi + 1, u_lo : u_hi + 1]
    vv, uu = np.nonzero(valid_depth_mask(window))
    uv = np.stack([uu + u_lo, vv + v_lo], axis=1).astype(float)
    cloud = back_project(intrinsics, uv, window[vv, uu]) if len(uv) else np.zeros((0, 3))
    cloud = cloud[np.linalg.norm(cloud - p_C, axis=1) <= radius]
    if config.voxel_size_m > 0 and len(cloud):
        cloud = voxel_downsample(cloud, None, config.voxel_size_m, corner="open3d")[0]
    distance = np.linalg.norm(cloud - p_C, axis=1)
    for _ in range(config.crop_tries):
        inside = distance <= radius
        if inside.sum() <= config.crop_max_points:
            break
        radius *= config.crop_shrink
    crop = cloud[distance <= radius]
    if len(crop) < config.crop_min_points:
        raise DepthError(
            f"only {len(crop)} valid depth points within {radius:.3f} m of the contact (need "
            f"{config.crop_min_points}): the depth around the contact is missing"
        )
    if len(crop) > config.crop_max_points:
        crop = crop[rng.choice(len(crop), config.crop_max_points, replace=False)]
    return crop, radius


def cluster_normals(
    normals: np.ndarray, clusters: int, fit_stride: int, seed: int, inits: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """k-means (inits restarts) fitted on every fit_stride-th unit normal, then labelling all: (unit
    centres (k, 3), member counts (k,)), largest cluster first (k <= clusters)."""
    fit_on = normals[:: max(fit_stride, 1)]
    clusters = min(clusters, len(np.unique(np.round(fit_on, 6), axis=0)))
    labels = kmeans(fit_on, clusters, inits, seed).predict(normals)
    used = [k for k in range(clusters) if np.any(labels == k)]
    centres = np.stack([normals[labels == k].mean(axis=0) for k in used])
    counts = np.array([np.sum(labels == k) for k in used])
    order = np.argsort(-counts, kind="stable")
    return centres[order] / np.linalg.norm(centres[order], axis=1, keepdims=True), counts[order]


def warm_up() -> None:
    """Load what a process's first lift would: open3d and its normal estimation (measured: the
    first lift_affordance 974 ms with scikit-learn's KMeans, the next ones 30-36 ms). RamPerception
    calls this when it is built, as it loads its models, so that no query pays it."""
    cloud = np.random.default_rng(0).normal(size=(64, 3)) * 0.05 + np.array([0.0, 0.0, 1.0])
    cluster_normals(estimate_normals(cloud, np.zeros(3), 0.1), clusters=2, fit_stride=1, seed=0, inits=1)


def choose_direction(
    intrinsics: CameraIntrinsics,
    contact_C: np.ndarray,
    candidates_C: np.ndarray,
    direction_uv: np.ndarray,
    probe_length: float,
) -> np.ndarray:
    """Angle (rad) between tau2D and the perspective image of each candidate direction at contact_C."""
    direction_uv = np.asarray(direction_uv, dtype=float) / np.linalg.norm(direction_uv)
    angles = np.full(len(candidates_C), np.pi)
    (uv0,) = project_points(intrinsics, contact_C[None])
    for index, n in enumerate(candidates_C):
        s = probe_length
        # Keep the probe in front of the camera (a candidate pointing at the camera from close by).
        if contact_C[2] + s * n[2] <= 1e-3:
            s = 0.5 * (contact_C[2] - 1e-3) / max(-n[2], 1e-9)
        (uv1,) = project_points(intrinsics, (contact_C + s * n)[None])
        image_direction = uv1 - uv0
        length = np.linalg.norm(image_direction)
        if length > 1e-6:
            angles[index] = np.arccos(np.clip(image_direction @ direction_uv / length, -1.0, 1.0))
    return angles


def estimate_support_normal(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    mask: np.ndarray | None,
    rng: np.random.Generator,
    inlier_m: float = 0.01,
    trials: int = 100,
    max_points: int = 4000,
) -> np.ndarray:
    """Unit normal (camera frame) of the largest plane among the valid depth pixels off the object
    mask (the table the object stands on), oriented towards the camera; DepthError if too few points."""
    usable = valid_depth_mask(depth)
    if mask is not None:
        usable &= ~np.asarray(mask, dtype=bool)
    vv, uu = np.nonzero(usable)
    if len(uu) < SUPPORT_MIN_POINTS:
        raise DepthError(f"only {len(uu)} valid depth pixels off the object: cannot fit the support plane")
    pick = rng.choice(len(uu), min(max_points, len(uu)), replace=False)
    points = back_project(
        intrinsics, np.stack([uu[pick], vv[pick]], 1).astype(float), depth[vv[pick], uu[pick]]
    )
    # Every trial's plane at once: the first with the most inliers wins.
    a, b, c = np.stack([points[rng.choice(len(points), 3, replace=False)] for _ in range(trials)], axis=1)
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    planar = norms >= 1e-9
    if not planar.any():
        raise DepthError("the depth off the object is degenerate: no support plane")
    normals = normals[planar] / norms[planar, None]
    offsets = np.einsum("ij,ij->i", a[planar], normals)
    counts = (np.abs(points @ normals.T - offsets) < inlier_m).sum(axis=0)
    best = int(np.argmax(counts))
    normal, a = normals[best], a[planar][best]
    inliers = points[np.abs((points - a) @ normal) < inlier_m]
    centred = inliers - inliers.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][2]
    return normal if normal @ -inliers.mean(axis=0) > 0 else -normal


def candidate_directions(
    centres_C: np.ndarray,
    up_C: np.ndarray | None,
    include_up: bool,
    max_descent_deg: float,
    max_ascent_deg: float = 90.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(candidates (M, 3), usable (M,) bool): the cluster centres, their negations and, with
    include_up, up; with up known, those more than max_descent_deg below or max_ascent_deg above
    the horizontal are not usable."""
    candidates = np.concatenate([centres_C, -centres_C])
    if up_C is None:
        return candidates, np.ones(len(candidates), dtype=bool)
    up = np.asarray(up_C, dtype=float) / np.linalg.norm(up_C)
    if include_up:
        candidates = np.concatenate([candidates, up[None]])
    elevation = candidates @ up
    usable = elevation >= -np.sin(np.deg2rad(max_descent_deg)) - 1e-9
    usable &= elevation <= np.sin(np.deg2rad(max_ascent_deg)) + 1e-9
    return candidates, usable


def lift_affordance(
    affordance: Affordance2D,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    seed: int = 0,
    config: LiftingConfig = LiftingConfig(),
    mask: np.ndarray | None = None,
    up_C: np.ndarray | None = None,
) -> Affordance3D:
    """Lift a 2D affordance to 3D with a depth image (H, W) in metres (0, NaN, inf = invalid).

    mask: (H, W) bool object mask; when given, c3D comes from a pixel on it (a contact without valid
    depth is replaced by the nearest valid pixel, which could otherwise lie on the background).
    up_C: the world's up in the camera frame (from the camera's pose), used by config.support_normal
    and config.max_descent_deg; None: estimated from the depth off the mask when they need it.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise PerceptionError(
            f"depth is {depth.shape} but the intrinsics describe {intrinsics.height}x{intrinsics.width}"
        )
    rng = np.random.default_rng(seed)
    u, v = nearest_valid_depth_pixel(depth, affordance.contact_uv, config.depth_search_radius_px, mask)
    contact_uv = np.array([u, v], dtype=float)
    (contact_C,) = back_project(intrinsics, contact_uv[None], np.array([depth[v, u]]))
    crop, radius = crop_cloud(depth, intrinsics, contact_C, config, rng)
    normals = estimate_normals(crop, np.zeros(3), config.normal_radius_m, config.normal_max_nn)
    if config.surface_radius_m > 0:  # a push: the surface it touches
        near = np.linalg.norm(crop - contact_C, axis=1) <= config.surface_radius_m
        if np.count_nonzero(near) >= config.clusters:
            normals = normals[near]
    centres, _ = cluster_normals(
        normals, config.clusters, config.kmeans_fit_stride, seed, config.kmeans_inits
    )
    if up_C is None and (config.support_normal or min(config.max_descent_deg, config.max_ascent_deg) < 90.0):
        up_C = estimate_support_normal(
            depth, intrinsics, mask, rng, config.support_inlier_m, config.support_trials
        )
    candidates, usable = candidate_directions(
        centres, up_C, config.support_normal, config.max_descent_deg, config.max_ascent_deg
    )
    angles = choose_direction(
        intrinsics, contact_C, candidates, affordance.direction_uv, config.probe_length_m
    )
    angles = np.where(usable, angles, np.pi)
    best = int(np.argmin(angles))
    if config.support_normal and up_C is not None:
        up_index = len(candidates) - 1  # candidate_directions puts up last
        if angles[up_index] <= angles[best] + np.deg2rad(config.up_margin_deg):
            best = up_index
    return Affordance3D(
        contact_C=contact_C,
        direction_C=candidates[best],
        contact_uv=contact_uv,
        candidates_C=candidates,
        usable=usable,
        angles=angles,
        crop_radius_m=float(radius),
        crop_points=len(crop),
    )
