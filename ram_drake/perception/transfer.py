"""2D affordance transfer: dense correspondence of the source's contact, its trajectory carried over.

The contact: the cosine similarity of the source contact's feature to the target's features is scored
at each feature map's own resolution and bilinearly upsampled to every pixel of the object's box
(REFERENCE section 4: as accurate as sampling every pixel, ~100x cheaper), optionally restricted to
the target's object mask; its arg-max is the transferred contact.
The trajectory after the contact, in one of two ways (TransferConfig.trajectory):
- "match" (the paper): every source waypoint is matched the same way, in the mask's grown box. The
  hand leaves the object after the contact (a drawer pulled towards the camera, a mug lifted), so
  those waypoints lie on background pixels and their matches are arbitrary;
- "displacement": the source waypoints' displacements from the source contact are carried over
  through a local map (identity, similarity or affine) fitted by RANSAC to correspondences of the
  object's pixels around the source contact (cached per record) in a window around the target's.
A RANSAC line fit (total least squares, any orientation) removes outliers: the contact is the first
transferred waypoint and the direction is the line's, oriented along the waypoint order.
Pixels are (u, v), u right, v down.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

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
class SourceAffordance:
    """What transfer needs of a memory record (its image's pixels, u right, v down).

    waypoint_features: (K, C) features at the waypoints, row 0 the contact; waypoints_uv: (K, 2);
    context_uv, context_features: (P, 2) object pixels around the contact and their (P, C) features
    (memory_features caches them), for the local map of the "displacement" trajectory.
    """

    waypoint_features: np.ndarray
    waypoints_uv: np.ndarray | None = None
    context_uv: np.ndarray | None = None
    context_features: np.ndarray | None = None


TRAJECTORY_MODES = ("match", "displacement")
LOCAL_MAPS = ("identity", "similarity", "affine")
# A RANSAC with this many trials per distinct sample set lists the sets instead (line_samples).
EXHAUSTIVE_RATIO = 20


@dataclass(frozen=True)
class TransferConfig:
    restrict_to_mask: bool = True  # match the contact only on pixels of the target's object mask
    box_margin: float = 0.0  # grow the contact's searched box around the mask by this fraction
    # Defaults measured with `ram-drake diagnose perception` on the memory split (13 tasks x 10 scenes
    # of held-out instances, seeds 5-9 and 15-19, a 5-episode-per-task memory): tau3D within 30 deg
    # of the true motion in 81% of the scenes (paper's settings: 33%), the contact on the part in 61%
    # (45%). Each default's own share is noted at it.
    # "displacement" | "match" (the paper; module docstring): 81% vs 60% directions right.
    trajectory: str = "displacement"
    # "match": the waypoints after the contact trace the hand, which has left the object: they are
    # searched on and off the mask, in the mask's box grown by this fraction. Forcing them onto the
    # object folds the motion back onto it and can reverse the direction.
    trajectory_box_margin: float = 0.5
    # "displacement": the local map's kind ("identity", or "similarity" / "affine" fitted to the
    # context's matches), the target window (pixels) around the transferred contact where the
    # source's context pixels are matched (on the mask), the RANSAC inlier distance (pixels) and the
    # fewest inliers a fitted map needs (fewer: the identity).
    local_map: str = "identity"  # directions right: identity 81%, similarity 78%, affine 72%
    local_window_px: float = 64.0
    local_inlier_px: float = 6.0
    local_min_inliers: int = 8
    local_trials: int = 200
    # Which record's affordance: the contact of each of the `candidate_records` best-ranked records is
    # transferred; a transfer is cycle-consistent when the target's feature at its contact finds its
    # nearest neighbour among the record's context pixels within cycle_px of the record's contact. The
    # most similar cycle-consistent contact wins (none: the best-ranked record). 1: the best-ranked
    # record, as the paper does: contacts on the part 45% (5 records: 61%).
    candidate_records: int = 5
    cycle_px: float = 8.0
    refine_radius_px: int = 8  # refine each match with full hypercolumns this close to it (0: off)
    # The direction is the line through the first direction_waypoints + 1 waypoints (0: all of them):
    # a door's handle follows an arc, whose start is the motion at the contact (all: 68% right).
    direction_waypoints: int = 3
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
    by full hypercolumn cosine: the product with each window's hypercolumns on the feature maps'
    own pixels (EncodedImage.products; a hypercolumn of L unit levels has norm sqrt(L))."""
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
    products = target.products(np.concatenate(windows))(torch.from_numpy(queries.astype(np.float32)))
    cosines = products.numpy() / np.sqrt(len(target.levels))  # (sum of window sizes, K)
    refined, similarity, start = [], [], 0
    for k, window in enumerate(windows):
        scores = cosines[start : start + len(window), k]
        start += len(window)
        refined.append(window[int(np.argmax(scores))])
        similarity.append(float(scores.max()))
    return np.array(refined), np.array(similarity)


def total_least_squares_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (2,), unit direction (2,)) of the line minimising perpendicular distances."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, vt[0]


def line_hypothesis(
    points: np.ndarray, sample: np.ndarray, threshold: float
) -> tuple[np.ndarray, tuple[int, float]] | None:
    """The inliers (N,) of the total-least-squares line through sample and their ranking key (inlier
    count, minus their distance sum), or None for a degenerate sample (coincident points)."""
    if np.ptp(sample, axis=0).max() < 1e-9:
        return None
    centroid, direction = total_least_squares_line(sample)
    normal = np.array([-direction[1], direction[0]])
    distance = np.abs((points - centroid) @ normal)
    inliers = distance < threshold
    return inliers, (int(inliers.sum()), -float(distance[inliers].sum()))


def line_samples(n: int, size: int, trials: int, rng: np.random.Generator) -> Iterator[tuple[int, ...]]:
    """The distinct point sets (sorted index tuples) `trials` RANSAC draws of `size` of n points
    give, each once, in the order first drawn. When there are at most trials / EXHAUSTIVE_RATIO
    sets (4 waypoints make 6 pairs) the draws would give every one of them (the chance of missing
    one is below 1e-8), so each is listed without drawing."""
    if math.comb(n, size) * EXHAUSTIVE_RATIO <= trials:
        yield from itertools.combinations(range(n), size)
        return
    seen: set[tuple[int, ...]] = set()
    for _ in range(trials):
        chosen = tuple(sorted(rng.choice(n, size=size, replace=False).tolist()))
        if chosen not in seen:
            seen.add(chosen)
            yield chosen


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
    for sample in line_samples(n, min_samples, trials, rng):
        hypothesis = line_hypothesis(points, points[list(sample)], threshold)
        if hypothesis is None:
            continue
        inliers, key = hypothesis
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
    """Contact and direction from transferred waypoints (K, 2), ordered as in the source record; the
    line is fitted to the first config.direction_waypoints + 1 of them (0: all)."""
    fitted = len(waypoints_uv)
    if config.direction_waypoints > 0:
        fitted = min(config.direction_waypoints + 1, fitted)
    _, direction, inliers = fit_line_ransac(
        waypoints_uv[:fitted],
        rng,
        config.ransac_threshold_px,
        config.ransac_min_samples,
        config.ransac_trials,
    )
    inliers = np.concatenate([inliers, np.zeros(len(waypoints_uv) - fitted, dtype=bool)])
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


def fit_local_map(
    source_uv: np.ndarray,
    target_uv: np.ndarray,
    kind: str,
    rng: np.random.Generator,
    threshold: float = 6.0,
    trials: int = 200,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC fit of target ~ A source + t to correspondences (N, 2) -> (A (2, 2), t (2,), inliers).

    kind: "similarity" (scale, rotation, translation: 2 points per hypothesis) or "affine" (3). The
    hypothesis with the most inliers (residual < threshold px) wins and is refitted to them by least
    squares. Too few correspondences for a hypothesis: PerceptionError.
    """
    source_uv, target_uv = np.asarray(source_uv, float), np.asarray(target_uv, float)
    if kind not in ("similarity", "affine"):
        raise PerceptionError(f"unknown local map {kind!r}: use one of {LOCAL_MAPS}")
    minimal = 2 if kind == "similarity" else 3
    if len(source_uv) < minimal:
        raise PerceptionError(f"a {kind} map needs at least {minimal} correspondences, got {len(source_uv)}")
    best = np.zeros(len(source_uv), dtype=bool)
    for _ in range(trials):
        sample = rng.choice(len(source_uv), size=minimal, replace=False)
        try:
            A, t = _least_squares_map(source_uv[sample], target_uv[sample], kind)
        except np.linalg.LinAlgError:
            continue
        inliers = np.linalg.norm(source_uv @ A.T + t - target_uv, axis=1) < threshold
        if inliers.sum() > best.sum():
            best = inliers
    if best.sum() < minimal:
        best = np.ones(len(source_uv), dtype=bool)
    A, t = _least_squares_map(source_uv[best], target_uv[best], kind)
    return A, t, best


def _least_squares_map(source: np.ndarray, target: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama, no reflection) or affine map source -> target."""
    if kind == "affine":
        design = np.concatenate([source, np.ones((len(source), 1))], axis=1)
        solution, _, rank, _ = np.linalg.lstsq(design, target, rcond=None)
        if rank < 3:
            raise np.linalg.LinAlgError("degenerate correspondences")
        return solution[:2].T, solution[2]
    mean_s, mean_t = source.mean(axis=0), target.mean(axis=0)
    ds, dt = source - mean_s, target - mean_t
    variance = float((ds**2).sum())
    if variance < 1e-9:
        raise np.linalg.LinAlgError("coincident correspondences")
    # Complex-number form of the 2D similarity: t_c = z s_c with z = scale * e^{i theta}.
    a = float((ds * dt).sum()) / variance
    b = float((ds[:, 0] * dt[:, 1] - ds[:, 1] * dt[:, 0]).sum()) / variance
    A = np.array([[a, -b], [b, a]])
    return A, mean_t - A @ mean_s


def local_map_at_contact(
    source: SourceAffordance,
    target: EncodedImage,
    target_mask: np.ndarray,
    contact_uv: np.ndarray,
    rng: np.random.Generator,
    config: TransferConfig,
) -> tuple[np.ndarray, int]:
    """The linear part A (2, 2) of the local map from the source's context around its contact to the
    target around contact_uv, and its inlier count (0 for the identity)."""
    if config.local_map not in LOCAL_MAPS:
        raise PerceptionError(f"unknown local map {config.local_map!r}: use one of {LOCAL_MAPS}")
    if config.local_map == "identity":
        return np.eye(2), 0
    if source.context_uv is None or source.context_features is None:
        raise PerceptionError("a fitted local map needs the record's context features (memory_features)")
    height, width = target_mask.shape
    u, v = contact_uv
    radius = config.local_window_px
    box = (
        max(u - radius, -0.5),
        max(v - radius, -0.5),
        min(u + radius, width - 0.5),
        min(v + radius, height - 0.5),
    )
    matched, _ = match_waypoints(
        np.asarray(source.context_features, dtype=np.float32), target, box, target_mask, refine_radius_px=0
    )
    A, _, inliers = fit_local_map(
        source.context_uv, matched, config.local_map, rng, config.local_inlier_px, config.local_trials
    )
    count = int(inliers.sum())
    if count < config.local_min_inliers or not np.all(np.isfinite(A)):
        return np.eye(2), 0
    return A, count


def transfer_contacts(
    sources: list[SourceAffordance],
    target: EncodedImage,
    target_mask: np.ndarray,
    config: TransferConfig = TransferConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Each source's contact matched in the target, in one pass: (uv (N, 2), similarity (N,))."""
    queries = np.stack([np.asarray(source.waypoint_features[0], dtype=np.float32) for source in sources])
    return match_waypoints(
        queries,
        target,
        transfer_box(target_mask, config),
        target_mask if config.restrict_to_mask else None,
        config.refine_radius_px,
    )


def cycle_distance(source: SourceAffordance, contact_feature: np.ndarray) -> float:
    """Pixels from the source's contact to the source context pixel whose feature is the nearest
    (cosine) to contact_feature, the target's hypercolumn (C,) at the transferred contact: the
    reverse match's miss (0: cycle-consistent)."""
    if source.context_uv is None or source.context_features is None:
        raise PerceptionError("a cycle check needs the record's context features (memory_features)")
    feature = np.asarray(contact_feature, dtype=np.float32)
    context = np.asarray(source.context_features, dtype=np.float32)
    scores = context @ feature / (np.linalg.norm(context, axis=1) * np.linalg.norm(feature) + 1e-12)
    nearest = np.asarray(source.context_uv, dtype=float)[int(np.argmax(scores))]
    return float(np.linalg.norm(nearest - np.asarray(source.context_uv, dtype=float)[0]))


@dataclass(frozen=True)
class SourceChoice:
    """Which of the candidate records transfer_affordance should use, and why."""

    index: int  # into the candidates (best-ranked first)
    contacts_uv: np.ndarray  # (N, 2) each candidate's transferred contact
    similarity: np.ndarray  # (N,) cosine of each contact match
    cycle_px: np.ndarray  # (N,) each reverse match's miss (pixels)


def choose_source(
    sources: list[SourceAffordance],
    target: EncodedImage,
    target_mask: np.ndarray,
    config: TransferConfig = TransferConfig(),
) -> SourceChoice:
    """Among candidate records (best-ranked first), the one whose contact transfers most similarly
    and cycle-consistently (TransferConfig.candidate_records, cycle_px)."""
    if not sources:
        raise PerceptionError("no candidate record to transfer from")
    contacts, similarity = transfer_contacts(sources, target, target_mask, config)
    if len(sources) == 1:
        return SourceChoice(0, contacts, similarity, np.zeros(1))
    features = target.sample(contacts)  # the target's hypercolumns at the contacts, in one pass
    cycles = np.array([cycle_distance(s, f) for s, f in zip(sources, features, strict=True)])
    consistent = np.flatnonzero(cycles <= config.cycle_px)
    index = int(consistent[np.argmax(similarity[consistent])]) if len(consistent) else 0
    return SourceChoice(index, contacts, similarity, cycles)


def transfer_affordance(
    source: SourceAffordance,
    target: EncodedImage,
    target_mask: np.ndarray,
    rng: np.random.Generator,
    config: TransferConfig = TransferConfig(),
    contact: tuple[np.ndarray, float] | None = None,
) -> Affordance2D:
    """Transfer a record's affordance (its waypoints in order; row 0 is the contact) onto an encoded
    target with object mask target_mask (H, W) bool. contact: the contact's (uv (2,), similarity)
    when already matched (choose_source)."""
    if config.trajectory not in TRAJECTORY_MODES:
        raise PerceptionError(
            f"unknown trajectory transfer {config.trajectory!r}: use one of {TRAJECTORY_MODES}"
        )
    features = np.asarray(source.waypoint_features)
    if contact is None:
        contact_uv, contact_similarity = transfer_contacts([source], target, target_mask, config)
    else:
        contact_uv = np.asarray(contact[0], dtype=float).reshape(1, 2)
        contact_similarity = np.array([float(contact[1])])
    if config.trajectory == "match":
        trajectory_box = mask_box(target_mask, config.trajectory_box_margin)
        trajectory_uv, trajectory_similarity = match_waypoints(
            features[1:], target, trajectory_box, None, config.refine_radius_px
        )
    else:
        if source.waypoints_uv is None:
            raise PerceptionError("displacement transfer needs the record's waypoints (SourceAffordance)")
        A, _ = local_map_at_contact(source, target, target_mask, contact_uv[0], rng, config)
        waypoints = np.asarray(source.waypoints_uv, dtype=float)
        trajectory_uv = contact_uv[0] + (waypoints[1:] - waypoints[0]) @ A.T
        trajectory_similarity = np.full(len(trajectory_uv), np.nan)
    uv = np.concatenate([contact_uv, trajectory_uv])
    similarity = np.concatenate([contact_similarity, trajectory_similarity])
    return affordance_from_waypoints(uv, similarity, rng, config)
