"""The handle's image mask and the distance-to-mask (DTM) metric of the paper's ablations.

A simulated label image names bodies, not parts: a door's handle carries the door's label. The
handle's mask is therefore computed from its box (PartSpec: size and pose): a pixel belongs to it
when the pixel's ray enters the box and, given a depth image, nothing nearer covers that spot.

    X_WP = episode.handle_pose(plant, plant_context)           # where the handle is now
    mask = part_mask(X_WP, episode.target.handle.size, intrinsics, X_WC, depth)
    dtm = distance_to_mask(contact_uv, mask)                    # pixels; 0 on the handle

Pixels are (u, v), u right, v down; poses are 4x4 (X_WC: camera C in world W, camera +z forward);
depth in metres along the camera's z axis, as Drake's depth images are.
"""

from __future__ import annotations

import numpy as np

from ram_drake.geometry import CameraIntrinsics, GeometryError, invert_pose, transform_points

DEPTH_TOLERANCE = 0.01  # m: a pixel whose depth is this much nearer than the box's surface is occluded


class PartNotVisibleError(ValueError):
    """The part's mask is empty (outside the image, behind the camera or fully occluded)."""


def part_depth(
    X_WP: np.ndarray, size: tuple[float, float, float], intrinsics: CameraIntrinsics, X_WC: np.ndarray
) -> np.ndarray:
    """(H, W) depth (m, along the camera's z) at which each pixel's ray enters the box of `size` (m)
    at pose X_WP; +inf where the ray misses it (0 where the camera is inside the box)."""
    X_WP, X_WC = (np.asarray(X, dtype=float) for X in (X_WP, X_WC))
    if X_WP.shape != (4, 4) or X_WC.shape != (4, 4):
        raise GeometryError(f"poses must be 4x4, got X_WP {X_WP.shape} and X_WC {X_WC.shape}")
    half = 0.5 * np.asarray(size, dtype=float)
    if half.shape != (3,) or np.any(half <= 0):
        raise GeometryError(f"the part's size must be three positive lengths (m), got {size}")
    entry = np.full((intrinsics.height, intrinsics.width), np.inf)
    corners_C = transform_points(invert_pose(X_WC) @ X_WP, _corners(half))
    if np.all(corners_C[:, 2] <= 0):
        return entry  # behind the camera
    (u0, v0), (u1, v1) = _pixel_window(intrinsics, corners_C)
    if u0 > u1 or v0 > v1:
        return entry
    u, v = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    # Rays p_C(t) = t * d_C with d_C's z = 1, so t is the depth along the camera's z axis.
    d_C = np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones(u.shape)], -1
    )
    X_PC = invert_pose(X_WP) @ X_WC
    d_P, o_P = d_C @ X_PC[:3, :3].T, X_PC[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o_P) / d_P, (half - o_P) / d_P
    t_near = np.maximum(np.nanmax(np.minimum(t1, t2), axis=-1), 0.0)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    # The slab test; a ray parallel to a slab gets +-inf there, which the test handles.
    entry[v0 : v1 + 1, u0 : u1 + 1] = np.where(t_far >= t_near, t_near, np.inf)
    return entry


def part_mask(
    X_WP: np.ndarray,
    size: tuple[float, float, float],
    intrinsics: CameraIntrinsics,
    X_WC: np.ndarray,
    depth: np.ndarray | None = None,
    depth_tolerance: float = DEPTH_TOLERANCE,
) -> np.ndarray:
    """(H, W) bool mask of the pixels that see the box of `size` (m) at pose X_WP.

    Without `depth` the mask is the box's full silhouette; with it (H, W metres, invalid = 0, NaN or
    inf), pixels where the scene is nearer than the box's surface by more than depth_tolerance (m)
    are occluded and left out.
    """
    entry = part_depth(X_WP, size, intrinsics, X_WC)
    mask = np.isfinite(entry)
    if depth is None:
        return mask
    depth = np.asarray(depth, dtype=float)
    if depth.shape != entry.shape:
        raise GeometryError(f"depth is {depth.shape}, the camera is {intrinsics.height}x{intrinsics.width}")
    with np.errstate(invalid="ignore"):
        occluded = np.isfinite(depth) & (depth > 0) & (depth < entry - depth_tolerance)
    return mask & ~occluded


def distance_to_mask(uv: np.ndarray, mask: np.ndarray) -> float:
    """Pixel distance from (u, v) to the nearest pixel of `mask` (0 inside it); the paper's DTM."""
    rows, cols = np.nonzero(np.asarray(mask, dtype=bool))
    if rows.size == 0:
        raise PartNotVisibleError("the part's mask is empty: it is out of view or fully occluded")
    u, v = np.asarray(uv, dtype=float).reshape(2)
    return float(np.sqrt(np.min((cols - u) ** 2 + (rows - v) ** 2)))


def _corners(half: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return signs * half


def _pixel_window(
    intrinsics: CameraIntrinsics, corners_C: np.ndarray
) -> tuple[tuple[int, int], tuple[int, int]]:
    """The image window (inclusive pixel bounds) that can see the box; the whole image if a corner
    lies behind the camera (its projection is then unbounded)."""
    if np.any(corners_C[:, 2] <= 1e-6):
        return (0, 0), (intrinsics.width - 1, intrinsics.height - 1)
    u = intrinsics.fx * corners_C[:, 0] / corners_C[:, 2] + intrinsics.cx
    v = intrinsics.fy * corners_C[:, 1] / corners_C[:, 2] + intrinsics.cy
    u0, v0 = max(int(np.floor(u.min())), 0), max(int(np.floor(v.min())), 0)
    u1 = min(int(np.ceil(u.max())), intrinsics.width - 1)
    v1 = min(int(np.ceil(v.max())), intrinsics.height - 1)
    return (u0, v0), (u1, v1)
