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
from pathlib import Path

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
        values = {name: getattr(self, name) for name in ("fx", "fy", "cx", "cy")}
        if not all(np.isfinite(value) for value in values.values()):
            raise GeometryError(f"intrinsics must be finite, got {values}")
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


def voxel_downsample(
    cloud: np.ndarray,
    normals: np.ndarray | None,
    voxel_size: float,
    corner: np.ndarray | str = "origin",
) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per occupied voxel (the mean of its points), in the voxels' sorted order; normals
    averaged and renormalised (voxels whose normals cancel are dropped). The project's one voxel
    grid: grasp sampling and lifting both use it.

    corner: a corner of the grid (3,); "origin" (the frame's origin, as the grasp sampler has it) or
    "open3d" (half a voxel below the cloud's lowest coordinates, as open3d's voxel_down_sample has
    it, and lifting since its normals were measured on real frames with it)."""
    if isinstance(corner, str):
        if corner not in ("origin", "open3d"):
            raise ValueError(f"corner must be a point, 'origin' or 'open3d', got {corner!r}")
        corner = np.zeros(3) if corner == "origin" else cloud.min(axis=0) - 0.5 * voxel_size
    keys = np.floor((cloud - corner) / voxel_size).astype(np.int64)
    keys -= keys.min(axis=0)
    extent = keys.max(axis=0) + 1
    if np.prod(extent.astype(float)) < 2.0**62:  # one integer per voxel, in the rows' sorted order
        keys = (keys[:, 0] * extent[1] + keys[:, 1]) * extent[2] + keys[:, 2]
    _, voxel_of, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    voxel_of = voxel_of.reshape(-1)

    def voxel_sums(values: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(voxel_of, values[:, j], len(counts)) for j in range(3)], axis=1)

    points = voxel_sums(cloud) / counts[:, None]
    if normals is None:
        return points, None
    normal_sums = voxel_sums(normals)
    norms = np.linalg.norm(normal_sums, axis=1)
    keep = norms > 1e-9  # opposite normals in one voxel cancel: no usable normal there
    return points[keep], normal_sums[keep] / norms[keep, None]


def estimate_normals(
    cloud: np.ndarray,
    viewpoint: np.ndarray,
    radius: float,
    max_nn: int = 30,
    indices: np.ndarray | None = None,
    tree=None,
) -> np.ndarray:
    """Unit normals by a local plane fit (the least-variance direction of the neighbours within
    radius, at most max_nn of them), each oriented towards the viewpoint (the camera; the origin of
    a camera-frame cloud).

    Every point's (N, 3) by open3d's hybrid search; or, given indices, only those points' (len(indices),
    3) by the same fit in numpy over a scipy cKDTree of the cloud (`tree`, built if not given), for
    samplers that need the normals of a few hundred seeds of a large cloud (47k points: 10 ms for
    300 seeds, where all by open3d take 350). Both agree on all but 0.05% of a grasp cloud's points.
    """
    cloud = np.asarray(cloud, dtype=float)
    viewpoint = np.asarray(viewpoint, dtype=float)
    if indices is None:
        import open3d as o3d

        points = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        points.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
        points.orient_normals_towards_camera_location(viewpoint)
        return np.asarray(points.normals)
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(cloud)
    indices = np.asarray(indices, dtype=int)
    k = min(max_nn, len(cloud))
    distances, neighbours = tree.query(cloud[indices], k=k, distance_upper_bound=radius)
    distances, neighbours = distances.reshape(len(indices), k), neighbours.reshape(len(indices), k)
    valid = np.isfinite(distances)
    points = cloud[np.where(valid, neighbours, 0)]
    counts = valid.sum(axis=1, keepdims=True)
    centred = np.where(
        valid[:, :, None],
        points - (points * valid[:, :, None]).sum(1, keepdims=True) / counts[:, :, None],
        0.0,
    )
    covariance = np.einsum("nki,nkj->nij", centred, centred)
    normals = np.linalg.eigh(covariance)[1][:, :, 0]  # the least-variance direction
    normals[counts[:, 0] < 3] = [0.0, 0.0, 1.0]  # too few neighbours for a plane
    flip = np.sum(normals * (viewpoint - cloud[indices]), axis=1) < 0
    normals[flip] *= -1
    return normals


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
            f"depth image has shape {depth.shape} but the intrinsics describe a "
            f"{intrinsics.width}x{intrinsics.height} image"
        )
    keep = valid_depth_mask(depth)
    if mask is not None:
        if mask.shape != depth.shape:
            raise GeometryError(f"mask shape {mask.shape} differs from depth shape {depth.shape}")
        keep &= mask.astype(bool)
    v, u = np.nonzero(keep)
    uv = np.stack([u, v], axis=1).astype(float)
    return back_project(intrinsics, uv, depth[v, u]), uv


# A .npy whose typical depth is beyond this many metres is in millimetres (a tabletop RGB-D camera sees
# 0.2-10 m; the same scene in millimetres reads 200-10000).
NPY_MILLIMETRE_MEDIAN_M = 20.0


def load_depth_image(path: str, depth_scale: float = 0.001) -> np.ndarray:
    """Read a depth image: a .npy of float metres, or a 16-bit PNG scaled by depth_scale (m per unit).

    A GeometryError names the file and what is wrong: an unreadable .npy, one of non-numbers (object or
    string dtype), or one whose values look like millimetres (median of the valid pixels above 20).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"depth image {path} does not exist")
    if path.suffix.lower() == ".npy":
        depth = _load_depth_npy(path)
    else:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as image:
                raw = np.asarray(image)
        except UnidentifiedImageError:
            raise GeometryError(
                f"{path} is not an image file PIL can read; a depth image is a 16-bit PNG or a .npy"
            ) from None
        if raw.dtype not in (np.uint16, np.int32, np.uint32, np.int16):
            raise GeometryError(
                f"{path} holds {raw.dtype} pixels; a depth PNG must be 16-bit (units of {depth_scale} m)"
            )
        depth = raw.astype(np.float32) * depth_scale
    if depth.ndim != 2:
        raise GeometryError(f"depth image {path} must be single-channel, got shape {depth.shape}")
    return depth


def _load_depth_npy(path: Path) -> np.ndarray:
    """A .npy depth image as float32 metres, checked (load_depth_image)."""
    try:
        raw = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:  # a bad header, an object array, a truncated file
        raise GeometryError(
            f"depth image {path} is not a readable .npy array ({error}); save depth with "
            "np.save(path, depth_in_metres.astype(np.float32))"
        ) from None
    if not isinstance(raw, np.ndarray):  # an .npz archive named .npy
        raw.close()
        raise GeometryError(f"depth image {path} is an .npz archive; a depth .npy holds one (H, W) array")
    if raw.dtype.kind not in "fiu":
        raise GeometryError(
            f"depth image {path} holds {raw.dtype} values; a depth .npy holds numbers (float metres)"
        )
    depth = raw.astype(np.float32)
    valid = depth[np.isfinite(depth) & (depth > 0)]
    if valid.size and float(np.median(valid)) > NPY_MILLIMETRE_MEDIAN_M:
        raise GeometryError(
            f"depth image {path} looks like millimetres (median {np.median(valid):.0f} over its valid "
            "pixels); a depth .npy holds metres: divide it by 1000, or save it as a 16-bit PNG in mm"
        )
    return depth


@dataclass(frozen=True)
class ImageCrop:
    """A box of an image cut out and resized: the object-centric view RAM compares.

    Original pixel (u, v) maps to ((u - u0 + 0.5) sx - 0.5, (v - v0 + 0.5) sy - 0.5) in the crop
    (pixel centres at integers, as everywhere in ram_drake). The crop is width x height pixels.
    """

    u0: int
    v0: int
    box_width: int  # pixels of the original image the crop covers
    box_height: int
    width: int  # pixels of the crop
    height: int

    @property
    def scale(self) -> tuple[float, float]:
        return self.width / self.box_width, self.height / self.box_height

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        sx, sy = self.scale
        uv = np.asarray(uv, dtype=float)
        return np.stack(
            [(uv[..., 0] - self.u0 + 0.5) * sx - 0.5, (uv[..., 1] - self.v0 + 0.5) * sy - 0.5], -1
        )

    def from_crop(self, uv: np.ndarray) -> np.ndarray:
        sx, sy = self.scale
        uv = np.asarray(uv, dtype=float)
        return np.stack(
            [(uv[..., 0] + 0.5) / sx - 0.5 + self.u0, (uv[..., 1] + 0.5) / sy - 0.5 + self.v0], -1
        )

    def intrinsics(self, intrinsics: CameraIntrinsics) -> CameraIntrinsics:
        """The camera that sees exactly the crop: same optical centre and frame, scaled pixels."""
        sx, sy = self.scale
        cx, cy = self.to_crop(np.array([intrinsics.cx, intrinsics.cy]))
        return CameraIntrinsics(self.width, self.height, intrinsics.fx * sx, intrinsics.fy * sy, cx, cy)

    def apply(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The crop of an (H, W) or (H, W, C) image; nearest=True for depth, masks and labels."""
        from PIL import Image

        box = np.asarray(image)[self.v0 : self.v0 + self.box_height, self.u0 : self.u0 + self.box_width]
        dtype = box.dtype
        resample = Image.Resampling.NEAREST if nearest else Image.Resampling.BILINEAR
        if dtype == np.bool_:
            box = box.astype(np.uint8)
        if not (box.ndim == 2 or (box.ndim == 3 and box.dtype == np.uint8)):
            raise GeometryError(f"cannot crop an image of shape {box.shape} and type {dtype}")
        return np.asarray(Image.fromarray(box).resize((self.width, self.height), resample)).astype(dtype)


def object_crop(mask: np.ndarray, margin: float = 0.5, long_side: int = 384) -> ImageCrop:
    """A crop around the mask's box grown by `margin` x its size on every side, resized so its
    longer side has `long_side` pixels (aspect kept). Raises GeometryError for an empty mask."""
    mask = np.asarray(mask, dtype=bool)
    v, u = np.nonzero(mask)
    if len(u) == 0:
        raise GeometryError("the object mask is empty: nothing to crop around")
    height, width = mask.shape
    du = int(np.ceil(margin * (u.max() - u.min() + 1)))
    dv = int(np.ceil(margin * (v.max() - v.min() + 1)))
    u0, u1 = max(u.min() - du, 0), min(u.max() + du + 1, width)
    v0, v1 = max(v.min() - dv, 0), min(v.max() + dv + 1, height)
    box_width, box_height = int(u1 - u0), int(v1 - v0)
    scale = long_side / max(box_width, box_height)
    return ImageCrop(
        int(u0),
        int(v0),
        box_width,
        box_height,
        max(int(round(box_width * scale)), 1),
        max(int(round(box_height * scale)), 1),
    )
