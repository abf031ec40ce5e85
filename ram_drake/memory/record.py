"""One demonstration in the affordance memory: an object-centric image, a task and 2D waypoints."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ram_drake.geometry import CameraIntrinsics

Source = Literal["robot", "hoi", "custom"]
SOURCES: tuple[str, ...] = ("robot", "hoi", "custom")


class RecordError(ValueError):
    """A record (or the raw data it is built from) is malformed; the message says which field."""


def read_only_copy(array: Any) -> np.ndarray:
    """A float copy of `array` that cannot be written to: records never share the caller's arrays."""
    copy = np.array(array, dtype=float)
    copy.flags.writeable = False
    return copy


@dataclass(frozen=True)
class CameraInfo:
    """What is known of the camera that took a record's image."""

    intrinsics: CameraIntrinsics
    X_WC: np.ndarray | None = None  # 4x4 pose of the camera in the world, when known

    def __post_init__(self) -> None:
        if self.X_WC is not None:
            try:
                X_WC = read_only_copy(self.X_WC)
            except (TypeError, ValueError):
                raise RecordError(f"camera X_WC must be a 4x4 matrix of numbers, got {self.X_WC!r}") from None
            object.__setattr__(self, "X_WC", X_WC)


@dataclass(frozen=True)
class AffordanceRecord:
    """A memory entry (I_S, T, C) of the RAM paper, plus what is needed to use and trace it.

    waypoints are (u, v) pixels in the record's image, u right, v down; waypoints[0] is the contact.
    image_path and mask_path are relative to the store's root.
    """

    record_id: str
    task: str  # e.g. "open the drawer"
    object_name: str  # e.g. "drawer"
    source: Source
    waypoints: np.ndarray  # (K, 2) float, K >= 2
    image_path: str
    mask_path: str
    image_size: tuple[int, int]  # (width, height) in pixels
    camera: CameraInfo | None = None
    provenance: dict[str, Any] = field(default_factory=dict)  # dataset, episode, frame, tool, ...

    def __post_init__(self) -> None:
        try:
            waypoints = read_only_copy(self.waypoints)
        except (TypeError, ValueError):
            raise RecordError(
                f"record {self.record_id!r}: waypoints must be (K >= 2, 2) numbers, got {self.waypoints!r}"
            ) from None
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or waypoints.shape[0] < 2:
            raise RecordError(
                f"record {self.record_id!r}: waypoints must be (K >= 2, 2) pixels, got {waypoints.shape}"
            )
        if not np.all(np.isfinite(waypoints)):
            raise RecordError(f"record {self.record_id!r}: waypoints contain NaN or inf")
        width, height = self.image_size
        u, v = waypoints[0]
        if not (0 <= u <= width - 1 and 0 <= v <= height - 1):
            raise RecordError(
                f"record {self.record_id!r}: contact ({u:.1f}, {v:.1f}) lies outside the "
                f"{width}x{height} image"
            )
        if self.source not in SOURCES:
            raise RecordError(f"record {self.record_id!r}: source must be one of {SOURCES}")
        if not self.task.strip():
            raise RecordError(f"record {self.record_id!r}: task text is empty")
        if not self.object_name.strip():
            raise RecordError(f"record {self.record_id!r}: object name is empty")
        object.__setattr__(self, "waypoints", waypoints)

    @property
    def contact(self) -> np.ndarray:
        return self.waypoints[0]
