"""2D affordance transfer: dense correspondence of the source waypoints, then a robust line fit.

For each source waypoint (a feature vector, sampled from the memory record's image), the cosine
similarity to every cell of the target's dense feature grid is scored at grid resolution, the score map
is bilinearly upsampled to pixels (REFERENCE section 4: as accurate as scoring every pixel, ~100x
cheaper), optionally restricted to the target's object mask, and its arg-max is the transferred point.
A RANSAC line fit (total least squares, any orientation) removes outliers: the contact is the first
transferred waypoint and the direction is the line's, oriented along the waypoint order.
Pixels are (u, v), u right, v down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional

from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import DenseFeatures, EncodedImage, mask_box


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
    restrict_to_mask: bool = True  # match only pixels on the target's object mask
    box_margin: float = 0.0  # grow the target grid's box by this fraction (useful without the mask)
    cell_px: float = 4.0  # target grid cell size, pixels (half the default backend's finest stride)
    max_cells: int = 96  # at most this many cells a side
    ransac_threshold_px: float = 5.0  # inlier distance to the line
    ransac_min_samples: int = 2  # points per hypothesis (2 = a minimal line)
    ransac_trials: int = 1000


def transfer_grid(encoded: EncodedImage, mask: np.ndarray, config: TransferConfig = TransferConfig()
                  ) -> DenseFeatures:
    """The target's dense features for transfer: cells of about config.cell_px over the mask's box."""
    u_min, v_min, u_max, v_max = mask_box(mask, config.box_margin)
    rows = int(np.clip(np.ceil((v_max - v_min) / config.cell_px), 1, config.max_cells))
    cols = int(np.clip(np.ceil((u_max - u_min) / config.cell_px), 1, config.max_cells))
    return encoded.dense(mask, (rows, cols), config.box_margin)


def match_waypoints(source_features: np.ndarray, target: DenseFeatures,
                    target_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Nearest neighbour (cosine) of each source feature (K, C) among the target's pixels.

    target_mask: (H, W) bool; when given, only pixels on it are candidates.
    Returns (uv (K, 2) pixels, similarity (K,)).
    """
    source = np.asarray(source_features, dtype=np.float32)
    if source.ndim != 2 or source.shape[1] != target.features.shape[2]:
        raise PerceptionError(
            f"source features are {source.shape} but the target has {target.features.shape[2]} channels: "
            "both must come from the same backend and settings"
        )
    rows, cols, channels = target.features.shape
    flat = np.ascontiguousarray(target.features.reshape(-1, channels))
    cells = functional.normalize(torch.from_numpy(flat), dim=1)
    queries = functional.normalize(torch.from_numpy(source), dim=1)
    scores = (queries @ cells.T).reshape(-1, 1, rows, cols)  # (K, 1, rows, cols)

    # Every whole pixel inside the grid's box, and its continuous cell coordinates.
    u_min, v_min, u_max, v_max = target.box
    u = np.arange(int(np.ceil(u_min)), int(np.floor(u_max)) + 1)
    v = np.arange(int(np.ceil(v_min)), int(np.floor(v_max)) + 1)
    uu, vv = np.meshgrid(u, v)
    gx = 2.0 * (uu - u_min) / (u_max - u_min) - 1.0  # align_corners=False: -1 and 1 are the box edges
    gy = 2.0 * (vv - v_min) / (v_max - v_min) - 1.0
    grid = torch.from_numpy(np.stack([gx, gy], axis=-1).astype(np.float32))[None]
    upsampled = functional.grid_sample(scores, grid.expand(len(source), -1, -1, -1), mode="bilinear",
                              padding_mode="border", align_corners=False)[:, 0]  # (K, Hp, Wp)
    if target_mask is not None:
        on_object = torch.from_numpy(np.asarray(target_mask, dtype=bool)[vv, uu])
        if not bool(on_object.any()):
            raise PerceptionError("target mask has no pixel inside the feature grid's box")
        upsampled = upsampled.masked_fill(~on_object, -np.inf)
    best = upsampled.reshape(len(source), -1).max(dim=1)
    flat = best.indices.numpy()
    uv = np.stack([uu.reshape(-1)[flat], vv.reshape(-1)[flat]], axis=1).astype(float)
    return uv, best.values.numpy().astype(float)


def total_least_squares_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (2,), unit direction (2,)) of the line minimising perpendicular distances."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, vt[0]


def fit_line_ransac(points: np.ndarray, rng: np.random.Generator, threshold: float = 5.0,
                    min_samples: int = 2, trials: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def affordance_from_waypoints(waypoints_uv: np.ndarray, similarity: np.ndarray, rng: np.random.Generator,
                              config: TransferConfig = TransferConfig()) -> Affordance2D:
    """Contact and direction from transferred waypoints (K, 2), ordered as in the source record."""
    centroid, direction, inliers = fit_line_ransac(
        waypoints_uv, rng, config.ransac_threshold_px, config.ransac_min_samples, config.ransac_trials)
    ordered = waypoints_uv[inliers]
    if float(np.sum(np.diff(ordered, axis=0) @ direction)) < 0:
        direction = -direction
    contact = waypoints_uv[0]
    if inliers[0]:
        contact = centroid + float((contact - centroid) @ direction) * direction
    count = int(inliers.sum())
    return Affordance2D(contact_uv=contact, direction_uv=direction / np.linalg.norm(direction),
                        waypoints_uv=waypoints_uv, similarity=similarity, inliers=inliers,
                        inlier_count=count, inlier_ratio=count / len(waypoints_uv))


def transfer_affordance(source_features: np.ndarray, target: DenseFeatures, target_mask: np.ndarray | None,
                        rng: np.random.Generator, config: TransferConfig = TransferConfig()) -> Affordance2D:
    """Transfer a record's waypoints (their features, (K, C), in order; row 0 is the contact)."""
    candidates_mask = target_mask if config.restrict_to_mask else None
    uv, similarity = match_waypoints(source_features, target, candidates_mask)
    return affordance_from_waypoints(uv, similarity, rng, config)
