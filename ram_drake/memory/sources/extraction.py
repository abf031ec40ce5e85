"""What every source produces (an ExtractedRecord), its error type, and batch ingestion into a store."""

from __future__ import annotations

import os
import zipfile
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ram_drake.fields import check_fields
from ram_drake.geometry import CameraIntrinsics, GeometryError
from ram_drake.memory.record import AffordanceRecord, CameraInfo, RecordError, read_only_copy
from ram_drake.memory.store import MemoryStore, MemoryStoreError


class SourceDataError(RecordError):
    """Raw data (an episode, a sequence, an annotation) cannot become a record; the message says why."""


@dataclass(frozen=True)
class ExtractedRecord:
    """A record ready to append: the arguments of MemoryStore.append.

    waypoints: (K >= 2, 2) pixels (u, v) in `image`, u right, v down; waypoints[0] is the contact.
    image: (H, W, 3) uint8 RGB (I_S). mask: (H, W) bool, True on the object.
    """

    task: str
    object_name: str
    source: str
    waypoints: np.ndarray
    image: np.ndarray
    mask: np.ndarray
    camera: CameraInfo | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "waypoints", read_only_copy(self.waypoints))
        except (TypeError, ValueError):
            raise SourceDataError(f"waypoints must be (K, 2) numbers, got {self.waypoints!r}") from None

    def append_to(self, store: MemoryStore) -> AffordanceRecord:
        return store.append(
            task=self.task,
            object_name=self.object_name,
            source=self.source,
            waypoints=self.waypoints,
            image=self.image,
            mask=self.mask,
            camera=self.camera,
            provenance=self.provenance,
        )


def intrinsics_from_K(K: np.ndarray, width: int, height: int) -> CameraIntrinsics:
    """The intrinsics of a width x height camera with intrinsic matrix K; SourceDataError if K is bad."""
    try:
        K = np.asarray(K, dtype=float)
        if not np.all(np.isfinite(K)):
            raise GeometryError("K contains NaN or inf")
        return CameraIntrinsics.from_matrix(K, width, height)
    except (GeometryError, TypeError, ValueError) as error:
        raise SourceDataError(f"K is not a valid intrinsic matrix: {error}") from None


def waypoints_until_image_exit(waypoints: np.ndarray, width: int, height: int) -> np.ndarray:
    """The leading waypoints that lie inside a width x height image (stops at the first that leaves;
    a NaN waypoint, e.g. a point behind the camera, counts as outside).

    A trajectory that leaves the image is cut there rather than clipped: clipping would bend its
    direction, and points outside the image have no pixel features to transfer.
    """
    waypoints = np.asarray(waypoints, dtype=float)
    u, v = waypoints[:, 0], waypoints[:, 1]
    inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    count = len(inside) if inside.all() else int(np.argmin(inside))
    return waypoints[:count]


def nearest_mask_pixel(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The (u, v) centre of the True pixel of `mask` nearest to the point uv (Euclidean, pixels)."""
    v, u = np.nonzero(mask)
    if len(u) == 0:
        raise SourceDataError("the object mask is empty")
    distances = (u - uv[0]) ** 2 + (v - uv[1]) ** 2
    best = int(np.argmin(distances))
    return np.array([u[best], v[best]], dtype=float)


def pixel_in_mask(mask: np.ndarray, uv: np.ndarray) -> bool:
    """Whether the pixel containing uv (rounded to the nearest centre) is True in mask."""
    u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
    height, width = mask.shape
    return 0 <= u < width and 0 <= v < height and bool(mask[v, u])


@dataclass(frozen=True)
class IngestOutcome:
    """What happened to one input file: the record added, or why it was skipped."""

    name: str
    record_id: str | None = None
    reason: str | None = None

    @property
    def added(self) -> bool:
        return self.record_id is not None


def ingest_files(
    store: MemoryStore,
    paths: Sequence[Path],
    extract: Callable[[Path], ExtractedRecord],
    on_outcome: Callable[[int, int, IngestOutcome], None] | None = None,
) -> list[IngestOutcome]:
    """Extract a record from each file and append it; bad files are reported, never written.

    on_outcome(i, n, outcome) is called after each file (1-based i) to show progress.
    """
    outcomes = []
    for number, path in enumerate(paths, start=1):
        try:
            record = extract(Path(path)).append_to(store)
            outcome = IngestOutcome(Path(path).stem, record_id=record.record_id)
        except (RecordError, MemoryStoreError, FileNotFoundError) as error:
            outcome = IngestOutcome(Path(path).stem, reason=str(error))
        outcomes.append(outcome)
        if on_outcome is not None:
            on_outcome(number, len(paths), outcome)
    return outcomes


def load_npz_fields(
    path: str | os.PathLike,
    source: str,
    noun: str,
    required: tuple[str, ...],
    optional: tuple[str, ...],
    texts: tuple[str, ...],
) -> dict[str, Any]:
    """The named arrays of a source .npz (source "robot episode", noun "episode"; or "HOI sequence",
    "sequence"), checked against its format: SourceDataError names a missing or unknown array;
    `texts` come back as str."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{source} {path} does not exist")
    try:
        arrays = np.load(path, allow_pickle=False)
        if not isinstance(arrays, np.lib.npyio.NpzFile):
            raise ValueError("it holds a single .npy array, not named arrays")
        with arrays:
            data = {name: arrays[name] for name in arrays.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        # A truncated or corrupt archive (BadZipFile, zlib.error), a bad array header (ValueError).
        raise SourceDataError(f"{path} is not a readable {noun} .npz ({error})") from None
    check_fields(data, required, optional, f"{noun} {path}", SourceDataError)
    return {name: str(value) if name in texts else value for name, value in data.items()}


def save_npz_fields(path: str | os.PathLike, source: Any, names: tuple[str, ...]) -> None:
    """Write a source's fields (those not None) as a compressed .npz."""
    arrays = {name: np.asarray(getattr(source, name)) for name in names if getattr(source, name) is not None}
    with open(path, "wb") as file:
        np.savez_compressed(file, **arrays)
