"""Synthetic, rendered-looking memory records: cabinets, drawers and microwaves drawn with PIL.

For `ram-drake perf perception` and tests: each object is a shaded box front at a random yaw (a
trapezoid, the far edge shorter), colour, size and position on a noisy wall-and-floor background,
with its handle (a horizontal bar on a drawer, a vertical bar on a cabinet door, a bar beside a dark
window on a microwave). Waypoints start on the handle (the contact) and follow a straight pull along
the front's normal, projected with the synthetic camera (synthetic_intrinsics), which also gives
each view a depth image.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from PIL import Image, ImageDraw

from ram_drake.geometry import CameraIntrinsics, back_project, object_crop, project_points

KINDS = {"drawer": "open the drawer", "cabinet": "open the cabinet", "microwave": "open the microwave"}
FIELD_OF_VIEW_Y = np.deg2rad(60.0)  # the synthetic camera's vertical field of view
FRONT_DISTANCE_M = 1.0  # the object's front crosses the optical axis this far away
WALL_DISTANCE_M = 2.0


def synthetic_intrinsics(width: int, height: int) -> CameraIntrinsics:
    return CameraIntrinsics.from_fov(width, height, FIELD_OF_VIEW_Y)


def front_normal(yaw: float) -> np.ndarray:
    """Outward unit normal (toward the camera) of a front turned by yaw, camera frame."""
    return np.array([np.sin(yaw), 0.0, -np.cos(yaw)])


def front_depth(intrinsics: CameraIntrinsics, yaw: float, u: np.ndarray) -> np.ndarray:
    """Depth z of the front plane (through (0, 0, FRONT_DISTANCE_M), normal front_normal(yaw)) at
    pixel columns u: n . p = n . (0, 0, d) gives z = d cos / (cos - sin x/z)."""
    x_over_z = (np.asarray(u, dtype=float) - intrinsics.cx) / intrinsics.fx
    return FRONT_DISTANCE_M * np.cos(yaw) / (np.cos(yaw) - np.sin(yaw) * x_over_z)


@dataclass(frozen=True)
class SyntheticObject:
    kind: str  # "drawer", "cabinet" or "microwave"
    task: str
    image: np.ndarray  # (H, W, 3) uint8 RGB
    mask: np.ndarray  # (H, W) bool
    waypoints: np.ndarray  # (K, 2) pixels (u, v), waypoints[0] the contact on the handle
    yaw: float  # rad, the front's turn about the vertical axis

    def depth(self) -> np.ndarray:
        """A depth image (metres) for this view with synthetic_intrinsics: the object (its mask) is the
        front plane, before a wall (the drawing's perspective is approximate: for lifting, not metrics)."""
        height, width = self.mask.shape
        u = np.arange(width)[None, :].repeat(height, axis=0)
        front = front_depth(synthetic_intrinsics(width, height), self.yaw, u)
        return np.where(self.mask, front, WALL_DISTANCE_M).astype(np.float32)


def draw_synthetic_object(
    kind: str, seed: int, width: int = 640, height: int = 480, waypoint_count: int = 10
) -> SyntheticObject:
    """One object of `kind` with pose, size and colours drawn from `seed`."""
    if kind not in KINDS:
        raise ValueError(f"unknown synthetic object kind {kind!r}; choose one of {sorted(KINDS)}")
    rng = np.random.default_rng(seed)
    scale = min(width, height)
    wall = rng.integers(150, 230, 3)
    image = Image.new("RGB", (width, height), tuple(int(c) for c in wall))
    draw = ImageDraw.Draw(image)
    horizon = int(height * rng.uniform(0.6, 0.8))
    draw.rectangle([0, horizon, width, height], fill=tuple(int(c) for c in wall * 0.6))

    aspect = {"drawer": (1.3, 0.55), "cabinet": (0.7, 1.1), "microwave": (1.4, 0.8)}[kind]
    size = scale * rng.uniform(0.35, 0.5)
    front_w, front_h = size * aspect[0], size * aspect[1]
    yaw = rng.uniform(-0.5, 0.5)  # rad; > 0 turns the front's right edge away
    cu = width * rng.uniform(0.4, 0.6)
    cv = min(horizon - 0.5 * front_h * 0.2, height * rng.uniform(0.45, 0.55))
    half_w = 0.5 * front_w * np.cos(yaw)
    shrink = 1.0 - 0.35 * abs(np.sin(yaw))  # the far edge looks shorter
    left_h = 0.5 * front_h * (shrink if yaw < 0 else 1.0)
    right_h = 0.5 * front_h * (shrink if yaw > 0 else 1.0)
    corners = [
        (cu - half_w, cv - left_h),
        (cu + half_w, cv - right_h),
        (cu + half_w, cv + right_h),
        (cu - half_w, cv + left_h),
    ]
    body = rng.integers(40, 220, 3)
    draw.polygon(corners, fill=tuple(int(c) for c in body))
    side = -1.0 if yaw > 0 else 1.0  # the visible side face, a darker sliver
    depth_px = 0.25 * size * abs(np.sin(yaw)) + 2
    edge = corners[0] if side < 0 else corners[1]
    edge_low = corners[3] if side < 0 else corners[2]
    side_face = [
        edge,
        (edge[0] + side * depth_px, edge[1] + 0.15 * depth_px),
        (edge_low[0] + side * depth_px, edge_low[1] - 0.15 * depth_px),
        edge_low,
    ]
    draw.polygon(side_face, fill=tuple(int(c) for c in body * 0.6))

    def front_point(s: float, t: float) -> tuple[float, float]:
        """Pixel of front coordinates s, t in [-1, 1] (s right, t down), bilinear in the corners."""
        top = np.interp(s, [-1, 1], [0, 1])
        u = cu + s * half_w
        v_top = cv - (left_h + (right_h - left_h) * top)
        v_bottom = cv + (left_h + (right_h - left_h) * top)
        return u, v_top + (t + 1) / 2 * (v_bottom - v_top)

    handle_colour = tuple(int(c) for c in rng.integers(0, 255, 3))
    thickness = max(2, int(size * 0.03))
    if kind == "drawer":
        seam = tuple(int(c) for c in body * 0.5)
        draw.line([front_point(-1, -0.1), front_point(1, -0.1)], fill=seam, width=2)
        a, b = front_point(-0.35, -0.55), front_point(0.35, -0.55)
        contact = front_point(rng.uniform(-0.2, 0.2), -0.55)
        draw.line([front_point(-0.35, 0.45), front_point(0.35, 0.45)], fill=handle_colour, width=thickness)
    elif kind == "cabinet":
        s = 0.75 * rng.choice([-1, 1])
        a, b = front_point(s, -0.3), front_point(s, 0.3)
        contact = front_point(s, rng.uniform(-0.2, 0.2))
        draw.line([front_point(0, -1), front_point(0, 1)], fill=tuple(int(c) for c in body * 0.5), width=2)
    else:
        window = [
            front_point(-0.85, -0.7),
            front_point(0.4, -0.7),
            front_point(0.4, 0.7),
            front_point(-0.85, 0.7),
        ]
        draw.polygon(window, fill=(20, 25, 30))
        a, b = front_point(0.65, -0.5), front_point(0.65, 0.5)
        contact = front_point(0.65, rng.uniform(-0.3, 0.3))
    draw.line([a, b], fill=handle_colour, width=thickness)

    # The pull, in 3D: from the contact on the front plane (as SyntheticObject.depth places it) along the
    # front's outward normal, 2 cm per waypoint, projected with the synthetic camera.
    intrinsics = synthetic_intrinsics(width, height)
    normal_C = front_normal(yaw)
    z = front_depth(intrinsics, yaw, np.array([contact[0]]))[0]
    (contact_C,) = back_project(intrinsics, np.array([contact]), np.array([z]))
    path_C = contact_C + np.arange(waypoint_count)[:, None] * 0.02 * normal_C
    waypoints = project_points(intrinsics, path_C)

    mask_image = Image.new("L", (width, height), 0)
    mask_draw = ImageDraw.Draw(mask_image)
    mask_draw.polygon(corners, fill=255)
    mask_draw.polygon(side_face, fill=255)
    noise = rng.normal(0.0, 6.0, (height, width, 3))
    pixels = np.clip(np.asarray(image).astype(float) + noise, 0, 255).astype(np.uint8)
    waypoints = np.clip(waypoints, 0, [width - 1, height - 1])
    return SyntheticObject(kind, KINDS[kind], pixels, np.asarray(mask_image) > 127, waypoints, float(yaw))


def object_centric_view(item: SyntheticObject) -> SyntheticObject:
    """The object cut to the object-centric view RAM perceives in (perception.pipeline's crop, the
    one `ram-drake collect` cuts its records to): image, mask and waypoints in the crop's pixels."""
    from ram_drake.perception.pipeline import OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE

    crop = object_crop(item.mask, OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE)
    waypoints = np.clip(crop.to_crop(item.waypoints), 0, [crop.width - 1, crop.height - 1])
    return replace(
        item, image=crop.apply(item.image), mask=crop.apply(item.mask, nearest=True), waypoints=waypoints
    )


def build_synthetic_memory(
    store,
    count: int,
    width: int = 640,
    height: int = 480,
    seed: int = 0,
    kinds: tuple[str, ...] = tuple(KINDS),
    first: int = 0,
    object_centric: bool = False,
) -> list[str]:
    """Append synthetic records first..count-1 (kinds in turn) to a MemoryStore; returns their ids.
    first > 0 completes a memory that holds records 0..first-1 of the same seed and size.
    object_centric: store each view cut to its object-centric crop (object_centric_view), as
    `ram-drake collect` stores its records; False: the whole width x height view."""
    ids = []
    for index in range(first, count):
        kind = kinds[index % len(kinds)]
        item = draw_synthetic_object(kind, seed * 1_000_003 + index, width, height)
        if object_centric:
            item = object_centric_view(item)
        record = store.append(
            task=item.task,
            object_name=kind,
            source="custom",
            waypoints=item.waypoints,
            image=item.image,
            mask=item.mask,
            provenance={"generator": "ram_drake.perception.synthetic", "seed": seed, "index": index},
        )
        ids.append(record.record_id)
    return ids
