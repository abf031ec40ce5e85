"""Pinhole cameras, projection and back-projection: the floor that memory, perception and control share.

Conventions (used across ram_drake):
- Pixel coordinates are (u, v): u to the right (column), v down (row), in pixels, with the centre of
  the top-left pixel at (0, 0).
- Camera frame C: +x right, +y down, +z forward along the optical axis (the OpenCV / Drake convention).
- Poses are 4x4 homogeneous matrices in monogram notation: X_WC maps points in C to W.
- Depth images are float32 metres; 0, NaN and +/-inf mark invalid pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class GeometryError(ValueError):
    """An input to a geometric routine is malformed (wrong shape, non-finite, out of the image)."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera: focal lengths and principal point in pixels, image size in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise GeometryError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise GeometryError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y: float) -> CameraIntrinsics:
        """A camera with square pixels and vertical field of view fov_y (rad), centred."""
        f = 0.5 * height / np.tan(0.5 * fov_y)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> CameraIntrinsics:
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3):
            raise GeometryError(f"intrinsic matrix must be 3x3, got {K.shape}")
        return cls(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def contains(self, uv: np.ndarray) -> np.ndarray:
        """Whether each (u, v) lies inside the image (rounded to the nearest pixel)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        u, v = np.round(uv[:, 0]), np.round(uv[:, 1])
        return (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)


def transform_points(X_AB: np.ndarray, p_B: np.ndarray) -> np.ndarray:
    """Apply a 4x4 pose to (N, 3) points (or one (3,) point)."""
    X_AB = np.asarray(X_AB, dtype=float)
    p_B = np.asarray(p_B, dtype=float)
    return p_B @ X_AB[:3, :3].T + X_AB[:3, 3]


def invert_pose(X_AB: np.ndarray) -> np.ndarray:
    X_AB = np.asarray(X_AB, dtype=float)
    X_BA = np.eye(4)
    X_BA[:3, :3] = X_AB[:3, :3].T
    X_BA[:3, 3] = -X_AB[:3, :3].T @ X_AB[:3, 3]
    return X_BA


def project_points(intrinsics: CameraIntrinsics, p_C: np.ndarray) -> np.ndarray:
    """Perspective projection of (N, 3) camera-frame points to (N, 2) pixels (u, v).

    Raises GeometryError for points on or behind the image plane.
    """
    p_C = np.atleast_2d(np.asarray(p_C, dtype=float))
    if p_C.shape[1] != 3:
        raise GeometryError(f"points must be (N, 3), got {p_C.shape}")
    z = p_C[:, 2]
    if np.any(~np.isfinite(p_C)) or np.any(z <= 0):
        raise GeometryError("cannot project points that are non-finite or not in front of the camera")
    u = intrinsics.fx * p_C[:, 0] / z + intrinsics.cx
    v = intrinsics.fy * p_C[:, 1] / z + intrinsics.cy
    return np.stack([u, v], axis=1)


def back_project(intrinsics: CameraIntrinsics, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) of pixels (N, 2) at depths (N,) in metres (depth along +z)."""
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    depth = np.atleast_1d(np.asarray(depth, dtype=float))
    if uv.shape[1] != 2 or depth.shape[0] != uv.shape[0]:
        raise GeometryError(f"need (N, 2) pixels and (N,) depths, got {uv.shape} and {depth.shape}")
    if not np.all(np.isfinite(depth) & (depth > 0)):
        raise GeometryError("depth must be finite and positive at every back-projected pixel")
    x = (uv[:, 0] - intrinsics.cx) / intrinsics.fx * depth
    y = (uv[:, 1] - intrinsics.cy) / intrinsics.fy * depth
    return np.stack([x, y, depth], axis=1)


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels whose depth is a usable measurement (finite and > 0)."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def depth_to_point_cloud(
    intrinsics: CameraIntrinsics, depth: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every valid depth pixel (optionally inside mask).

    Returns (cloud_C (N, 3) metres, uv (N, 2) pixel coordinates of each point).
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise GeometryError(
            f"depth image is {depth.shape[1]}x{depth.shape[0]} but the intrinsics describe "
            f"{intrinsics.width}x{intrinsics.height}"
        )
    keep = valid_depth_mask(depth)
    if mask is not None:
        if mask.shape != depth.shape:
            raise GeometryError(f"mask shape {mask.shape} differs from depth shape {depth.shape}")
        keep &= mask.astype(bool)
    v, u = np.nonzero(keep)
    uv = np.stack([u, v], axis=1).astype(float)
    return back_project(intrinsics, uv, depth[v, u]), uv


def load_depth_image(path: str, depth_scale: float = 0.001) -> np.ndarray:
    """Read a depth image: a .npy of float metres, or a 16-bit PNG scaled by depth_scale (m per unit)."""
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"depth image {path} does not exist")
    if path.suffix == ".npy":
        depth = np.load(path).astype(np.float32)
    else:
        from PIL import Image

        with Image.open(path) as image:
            raw = np.asarray(image)
        if raw.dtype not in (np.uint16, np.int32, np.uint32, np.int16):
            raise GeometryError(
                f"{path} holds {raw.dtype} pixels; a depth PNG must be 16-bit (units of {depth_scale} m)"
            )
        depth = raw.astype(np.float32) * depth_scale
    if depth.ndim != 2:
        raise GeometryError(f"depth image {path} must be single-channel, got shape {depth.shape}")
    return depth
