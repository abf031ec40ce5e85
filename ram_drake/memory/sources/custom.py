"""Custom two-click annotations -> affordance records (RAM section 3.1, "Custom Data").

A user picks a start pixel (the contact) and an end pixel (where the post-contact motion goes) on any
image; the waypoints are linearly interpolated between them. An object mask is optional: without one
the whole image stands for the object, and the record's provenance says so (retrieval then compares
whole images, which works best for object-centric photos).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ram_drake.memory.sources.extraction import ExtractedRecord, SourceDataError, pixel_in_mask

DEFAULT_WAYPOINTS = 10
# A straight two-click motion needs few points (RAM's records carry about 10); more only bloats the store.
MAX_WAYPOINTS = 100


def interpolate_waypoints(start: np.ndarray, end: np.ndarray, count: int = DEFAULT_WAYPOINTS) -> np.ndarray:
    """(count, 2) pixels evenly spaced from start to end, both included (2 <= count <= MAX_WAYPOINTS)."""
    if count < 2:
        raise SourceDataError(f"need at least 2 waypoints, got {count}")
    if count > MAX_WAYPOINTS:
        raise SourceDataError(f"at most {MAX_WAYPOINTS} waypoints, got {count}")
    fractions = np.linspace(0.0, 1.0, count)[:, None]
    return (1.0 - fractions) * np.asarray(start, float) + fractions * np.asarray(end, float)


def extract_custom_record(
    image: np.ndarray,
    task: str,
    object_name: str,
    start: tuple[float, float],
    end: tuple[float, float],
    mask: np.ndarray | None = None,
    waypoint_count: int = DEFAULT_WAYPOINTS,
    image_name: str = "image",
) -> ExtractedRecord:
    """A record from an image, a task, the object's name and two (u, v) pixels (u right, v down).

    start: the contact, inside the image and (if a mask is given) on the object.
    end: where the motion goes, inside the image and different from start.
    mask: (H, W) bool object mask, or None for the whole image.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise SourceDataError(f"image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    for name, uv in (("start", start), ("end", end)):
        if uv.shape != (2,) or not np.all(np.isfinite(uv)):
            raise SourceDataError(f"{name} must be a (u, v) pixel, got {uv.tolist()}")
        if not (0 <= uv[0] <= width - 1 and 0 <= uv[1] <= height - 1):
            raise SourceDataError(
                f"{name} pixel ({uv[0]:g}, {uv[1]:g}) lies outside the {width}x{height} image "
                f"(u in [0, {width - 1}], v in [0, {height - 1}])"
            )
    if np.allclose(start, end):
        raise SourceDataError("start and end are the same pixel: the end must show the motion's direction")
    provenance = {
        "annotation": "two clicks",
        "image": image_name,
        "start": start.tolist(),
        "end": end.tolist(),
    }
    if mask is None:
        mask = np.ones((height, width), dtype=bool)
        provenance["mask"] = "whole image (no object mask given)"
    else:
        mask = np.asarray(mask).astype(bool)
        if mask.shape != (height, width):
            size = f"{mask.shape[1]}x{mask.shape[0]}" if mask.ndim == 2 else f"of shape {mask.shape}"
            raise SourceDataError(f"mask is {size} but the image is {width}x{height}")
        if not pixel_in_mask(mask, start):
            raise SourceDataError(
                f"start pixel ({start[0]:g}, {start[1]:g}) is not on the object mask; the contact must lie "
                f"on the object"
            )
        provenance["mask"] = "given"
    return ExtractedRecord(
        task=task,
        object_name=object_name,
        source="custom",
        waypoints=interpolate_waypoints(start, end, waypoint_count),
        image=image,
        mask=mask,
        provenance=provenance,
    )


def load_rgb_image(path: str | os.PathLike) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB."""
    return rgb_image_from_bytes(_read_file(path, "image"), str(path))


def load_mask_image(path: str | os.PathLike) -> np.ndarray:
    """A mask image file as (H, W) bool: non-zero pixels (of a grey-scale or binary image) are the object."""
    return mask_image_from_bytes(_read_file(path, "mask"), f"mask {path}")


def _read_file(path: str | os.PathLike, what: str) -> bytes:
    path = Path(path)
    if path.is_dir():
        raise SourceDataError(f"{what} {path} is a directory, not an image file")
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist")
    try:
        return path.read_bytes()
    except OSError as error:  # permissions, an I/O error
        raise SourceDataError(f"{what} {path} cannot be read: {error.strerror or error}") from None


def rgb_image_from_bytes(data: bytes, name: str = "image") -> np.ndarray:
    """The bytes of an image file (PNG, JPEG, ...) as (H, W, 3) uint8 RGB; `name` is for the error."""
    return np.asarray(_open_image(data, name).convert("RGB"))


def mask_image_from_bytes(data: bytes, name: str = "mask") -> np.ndarray:
    """The bytes of a mask image file as (H, W) bool, non-zero pixels the object (see load_mask_image)."""
    pixels = np.asarray(_open_image(data, name).convert("L"))
    if not pixels.any():
        raise SourceDataError(f"{name} is empty (every pixel is 0)")
    return pixels > 0


def _open_image(data: bytes, name: str):
    import io

    from PIL import Image, UnidentifiedImageError

    try:
        image = Image.open(io.BytesIO(data))
        image.load()
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError):
        raise SourceDataError(f"{name} is not an image file PIL can read") from None
    return image
