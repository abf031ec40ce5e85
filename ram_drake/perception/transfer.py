"""2D affordance transfer: dense correspondence of the source waypoints, then a robust line fit.

For each source waypoint (a feature vector, sampled from the memory record's image), the cosine
similarity to the target's features is scored at each feature map's own resolution and bilinearly
upsampled to every pixel of the object's box (REFERENCE section 4: as accurate as sampling every
pixel, ~100x cheaper), optionally restricted to the target's object mask; its arg-max is the
transferred point.
A RANSAC line fit (total least squares, any orientation) removes outliers: the contact is the first
transferred waypoint and the direction is the line's, oriented along the waypoint order.
Pixels are (u, v), u right, v down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import EncodedImage, mask_box


@dataclass(frozen=True)
class Affordance2D:
    """The transferred affordance in the target image (pixels, u right, v down)."""

    contact_uv: np.ndarray  # (2,) c2D
    direction_uv: np.ndarray  # (2,) unit tau2D, along the waypoint order
    waypoints_uv: np.ndarray  # (K, 2) every transferred waypoint
    similarity: np.ndarray  # (K,) cosine similarity of each waypoint's best match
    inliers: np.ndarray  # (K,) bool, RANSAC inliers
    inlier_count: int
    inlier_ratio: float


@dataclass(frozen=True)
class TransferConfig:
    restrict_to_mask: bool = True  # match the contact only on pixels of the target's object mask
    box_margin: float = 0.0  # grow the contact's searched box around the mask by this fraction
    # The waypoints after the contact trace the hand, which has left the object (a drawer's handle
    # pulled towards the camera, a lid lifted): they are searched on and off the mask, in the mask's
    # box grown by this fraction. Forcing them onto the object folds the motion back onto it and can
    # reverse the direction.
    trajectory_box_margin: float = 0.5
    refine_radius_px: int = 8  # refine each match with full hypercolumns this close to it (0: off)
    ransac_threshold_px: float = 5.0  # inlier distance to the line
    ransac_min_samples: int = 2  # points per hypothesis (2 = a minimal line)
    ransac_trials: int = 1000


def transfer_box(
    mask: np.ndarray, config: TransferConfig = TransferConfig()
) -> tuple[float, float, float, float]:
    """The target pixels searched for matches: the mask's box grown by config.box_margin."""
    return mask_box(mask, config.box_margin)


def match_waypoints(
    source_features: np.ndarray,
    target: EncodedImage,
    box: tuple[float, float, float, float],
    target_mask: np.ndarray | None = None,
    refine_radius_px: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest neighbour (cosine) of each source feature (K, C) among the target's pixels in box.

    box: (u_min, v_min, u_max, v_max) pixel edges; target_mask: (H, W) bool, when given only pixels
    on it are candidates. Coarse: level-resolution scores upsampled to every pixel (interpolated
    cosines blur the peak by up to a stride). Fine: full hypercolumns sampled at every pixel within
    refine_radius_px of the coarse pick (0: no refinement).
    Returns (uv (K, 2) pixels, similarity (K,)).
    """
    u_min, v_min, u_max, v_max = box
    u = np.arange(int(np.ceil(u_min)), int(np.floor(u_max)) + 1)
    v = np.arange(int(np.ceil(v_min)), int(np.floor(v_max)) + 1)
    uu, vv = (grid.reshape(-1) for grid in np.meshgrid(u, v))
    if target_mask is not None:
        on_object = np.asarray(target_mask, dtype=bool)[vv, uu]
        if not on_object.any():
            raise PerceptionError("target mask has no pixel inside the search box")
        uu, vv = uu[on_object], vv[on_object]
    scores = target.similarity(source_features, np.stack([uu, vv], axis=1))  # (K, N)
    best = scores.max(dim=1)
    index = best.indices.numpy()
    uv = np.stack([uu[index], vv[index]], axis=1).astype(float)
    similarity = best.values.numpy().astype(float)
    if refine_radius_px > 0:
        candidates = np.zeros(target.image_shape, dtype=bool)
        candidates[vv, uu] = True
        uv, similarity = refine_matches(source_features, target, uv, candidates, refine_radius_px)
    return uv, similarity


def refine_matches(
    source_features: np.ndarray,
    target: EncodedImage,
    coarse_uv: np.ndarray,
    candidates: np.ndarray,
    radius_px: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Best candidate pixel (candidates: (H, W) bool) within radius_px of each coarse match (K, 2),
    by full hypercolumn cosine."""
    steps = np.arange(-radius_px, radius_px + 1)
    offsets = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2)
    offsets = offsets[np.hypot(offsets[:, 0], offsets[:, 1]) <= radius_px]
    height, width = candidates.shape
    windows = []
    for uv in coarse_uv.astype(int):
        window = uv + offsets
        inside = (window[:, 0] >= 0) & (window[:, 0] < width) & (window[:, 1] >= 0) & (window[:, 1] < height)
        window = window[inside]
        windows.append(window[candidates[window[:, 1], window[:, 0]]].astype(float))
    queries = source_features / np.linalg.norm(source_features, axis=1, keepdims=True)
    features = target.sample(np.concatenate(windows))
    features /= np.linalg.norm(features, axis=1, keepdims=True)
    refined, similarity, start = [], [], 0
    for query, window in zip(queries, windows, strict=True):
        scores = features[start : start + len(window)] @ query
        start += len(window)
        refined.append(window[int(np.argmax(scores))])
        similarity.append(float(scores.max()))
    return np.array(refined), np.array(similarity)


def total_least_squares_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (2,), unit direction (2,)) of the line minimising perpendicular distances."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, vt[0]


def fit_line_ransac(
    points: np.ndarray,
    rng: np.random.Generator,
    threshold: float = 5.0,
    min_samples: int = 2,
    trials: int = 1000,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC over total-least-squares lines, in any orientation (vertical lines included).

    The hypothesis with the most inliers (perpendicular distance < threshold px) wins; ties go to the
    smaller inlier residual. The winner is refitted to its inliers.
    Returns (point on the line (2,), unit direction (2,), inliers (N,) bool).
    """
    points = np.asarray(points, dtype=float)
    n = len(points)
    if n < 2:
        raise PerceptionError(f"a line needs at least 2 points, got {n}")
    if np.ptp(points, axis=0).max() < 1e-9:
        raise PerceptionError("all transferred waypoints coincide: no direction can be fitted")
    min_samples = min(max(min_samples, 2), n)
    best_inliers, best_key = None, None
    for _ in range(trials):
        sample = points[rng.choice(n, size=min_samples, replace=False)]
        if np.ptp(sample, axis=0).max() < 1e-9:
            continue
        centroid, direction = total_least_squares_line(sample)
        normal = np.array([-direction[1], direction[0]])
        distance = np.abs((points - centroid) @ normal)
        inliers = distance < threshold
        key = (int(inliers.sum()), -float(distance[inliers].sum()))
        if best_key is None or key > best_key:
            best_inliers, best_key = inliers, key
    if best_inliers is None or best_inliers.sum() < 2:
        best_inliers = np.ones(n, dtype=bool)
    centroid, direction = total_least_squares_line(points[best_inliers])
    return centroid, direction, best_inliers


def affordance_from_waypoints(
    waypoints_uv: np.ndarray,
    similarity: np.ndarray,
    rng: np.random.Generator,
    config: TransferConfig = TransferConfig(),
) -> Affordance2D:
    """Contact and direction from transferred waypoints (K, 2), ordered as in the source record."""
    _, direction, inliers = fit_line_ransac(
        waypoints_uv, rng, config.ransac_threshold_px, config.ransac_min_samples, config.ransac_trials
    )
    ordered = waypoints_uv[inliers]
    if float(np.sum(np.diff(ordered, axis=0) @ direction)) < 0:
        direction = -direction
    # The contact is the matched pixel itself: the line gives only the direction (projecting the contact
    # onto it could move it up to ransac_threshold_px off the mask, or out of the image).
    contact = np.array(waypoints_uv[0], dtype=float)
    count = int(inliers.sum())
    return Affordance2D(
        contact_uv=contact,
        direction_uv=direction / np.linalg.norm(direction),
        waypoints_uv=waypoints_uv,
        similarity=similarity,
        inliers=inliers,
        inlier_count=count,
        inlier_ratio=count / len(waypoints_uv),
    )


def transfer_affordance(
    source_features: np.ndarray,
    target: EncodedImage,
    target_mask: np.ndarray,
    rng: np.random.Generator,
    config: TransferConfig = TransferConfig(),
) -> Affordance2D:
    """Transfer a record's waypoints (their features (K, C), in order; row 0 is the contact) onto an
    encoded target with object mask target_mask (H, W) bool."""
    candidates_mask = target_mask if config.restrict_to_mask else None
    contact_uv, contact_similarity = match_waypoints(
        source_features[:1],
        target,
        transfer_box(target_mask, config),
        candidates_mask,
        config.refine_radius_px,
    )
    trajectory_box = mask_box(target_mask, config.trajectory_box_margin)
    trajectory_uv, trajectory_similarity = match_waypoints(
        source_features[1:], target, trajectory_box, None, config.refine_radius_px
    )
    uv = np.concatenate([contact_uv, trajectory_uv])
    similarity = np.concatenate([contact_similarity, trajectory_similarity])
    return affordance_from_waypoints(uv, similarity, rng, config)
