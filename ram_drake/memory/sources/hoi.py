"""Human-object interaction sequences (HOI4D-like) -> affordance records, as in RAM's section 3.1.

Sequence format: one .npz file per action segment (write one with `save_hoi_sequence`) holding

    rgb             (T, H, W, 3) uint8   the video's frames, RGB
    hand_keypoints  (T, 21, 2) float     the 21 hand keypoints per frame as (u, v) pixels (u right,
                                         v down); NaN where a keypoint (or the hand) is not detected
    object_masks    (T, H, W) bool       the manipulated object's pixels per frame
    segment         (2,) int             the action segment [start, end) in frames
    task            str                  the segment's task ("open the drawer")
    object_name     str, optional        default: extracted from the task text
    K               (3, 3) float, optional   camera intrinsics, kept as the record's camera info

Extraction (`extract_hoi_record`), following the paper and its appendix "HOI Data":
- I_S is the segment's start frame, with its object mask;
- for each frame of the segment, the waypoint is the mean of the hand keypoints that fall inside that
  frame's object mask; frames with no keypoint in the mask are skipped;
- the whole trajectory is shifted so that the contact (the first waypoint) lies on the object in I_S:
  if it is not on a mask pixel of I_S, every waypoint moves by the offset from the contact to the
  nearest mask pixel;
- the trajectory is cut where it leaves the image.
A segment with fewer than 2 usable frames, an empty start-frame mask or a malformed file raises
SourceDataError with the reason.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ram_drake.memory.object_names import object_name_from_task
from ram_drake.memory.record import CameraInfo
from ram_drake.memory.sources.extraction import (
    ExtractedRecord,
    SourceDataError,
    intrinsics_from_K,
    load_npz_fields,
    nearest_mask_pixel,
    pixel_in_mask,
    save_npz_fields,
    waypoints_until_image_exit,
)

HAND_KEYPOINTS = 21
_REQUIRED_KEYS = ("rgb", "hand_keypoints", "object_masks", "segment", "task")
_OPTIONAL_KEYS = ("object_name", "K")


@dataclass(frozen=True)
class HoiSequence:
    """One action segment in the format of the module docstring."""

    rgb: np.ndarray
    hand_keypoints: np.ndarray
    object_masks: np.ndarray
    segment: tuple[int, int]
    task: str
    object_name: str | None = None
    K: np.ndarray | None = None

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        if rgb.ndim != 4 or rgb.shape[3] != 3 or rgb.dtype != np.uint8 or rgb.shape[0] == 0:
            raise SourceDataError(f"rgb must be (T, H, W, 3) uint8 frames, got {rgb.shape} {rgb.dtype}")
        frames, height, width = rgb.shape[:3]
        if np.shape(self.hand_keypoints) != (frames, HAND_KEYPOINTS, 2):
            raise SourceDataError(
                f"hand_keypoints must be ({frames}, {HAND_KEYPOINTS}, 2) pixels, "
                f"got {np.shape(self.hand_keypoints)}"
            )
        if np.shape(self.object_masks) != (frames, height, width):
            raise SourceDataError(
                f"object_masks must be ({frames}, {height}, {width}), got {np.shape(self.object_masks)}"
            )
        if np.shape(self.segment) != (2,):
            raise SourceDataError(f"segment must be [start, end), got {self.segment!r}")
        start, end = (int(x) for x in self.segment)
        if not 0 <= start < end <= frames:
            raise SourceDataError(f"segment [{start}, {end}) is not a non-empty range of the {frames} frames")
        if self.K is not None and np.shape(self.K) != (3, 3):
            raise SourceDataError(f"K must be 3x3, got {np.shape(self.K)}")
        if not str(self.task).strip():
            raise SourceDataError("task is empty")
        object.__setattr__(self, "segment", (start, end))


def load_hoi_sequence(path: str | os.PathLike) -> HoiSequence:
    """Read a sequence .npz (format in the module docstring); SourceDataError names what is wrong."""
    data = load_npz_fields(
        path, "HOI sequence", "sequence", _REQUIRED_KEYS, _OPTIONAL_KEYS, ("task", "object_name")
    )
    try:
        return HoiSequence(**data)
    except SourceDataError as error:
        raise SourceDataError(f"{path}: {error}") from None


def save_hoi_sequence(path: str | os.PathLike, sequence: HoiSequence) -> None:
    """Write a sequence in the format of the module docstring."""
    save_npz_fields(path, sequence, _REQUIRED_KEYS + _OPTIONAL_KEYS)


def hand_waypoints(
    hand_keypoints: np.ndarray, object_masks: np.ndarray, start: int, end: int
) -> tuple[np.ndarray, list[int]]:
    """Per-frame mean of the keypoints inside that frame's mask, over frames [start, end).

    Returns ((N, 2) waypoints in pixels, the N frames they come from); frames without a keypoint in
    the mask (or without a hand) are skipped.
    """
    waypoints, frames = [], []
    for t in range(start, end):
        keypoints = np.asarray(hand_keypoints[t], dtype=float)
        detected = keypoints[np.all(np.isfinite(keypoints), axis=1)]
        inside = [pixel_in_mask(object_masks[t], uv) for uv in detected]
        if any(inside):
            waypoints.append(detected[inside].mean(axis=0))
            frames.append(t)
    return np.array(waypoints).reshape(-1, 2), frames


def extract_hoi_record(
    sequence: HoiSequence, sequence_name: str = "sequence", object_name: str | None = None
) -> ExtractedRecord:
    """Turn one HOI action segment into a record (module docstring); SourceDataError says why not."""
    start, end = sequence.segment
    masks = np.asarray(sequence.object_masks).astype(bool)
    mask_S = masks[start]
    if not mask_S.any():
        raise SourceDataError(f"the object mask of the segment's start frame {start} is empty")
    waypoints, frames = hand_waypoints(sequence.hand_keypoints, masks, start, end)
    if len(waypoints) < 2:
        raise SourceDataError(
            f"only {len(waypoints)} frame(s) of segment [{start}, {end}) have hand keypoints on the object; "
            f"a trajectory needs 2"
        )
    shift = np.zeros(2)
    if not pixel_in_mask(mask_S, waypoints[0]):
        shift = nearest_mask_pixel(mask_S, waypoints[0]) - waypoints[0]
    height, width = mask_S.shape
    shifted = waypoints_until_image_exit(waypoints + shift, width, height)
    if len(shifted) < 2:
        raise SourceDataError("the shifted hand trajectory leaves the image right after the contact")
    camera = None if sequence.K is None else CameraInfo(intrinsics_from_K(sequence.K, width, height))
    task = str(sequence.task)
    return ExtractedRecord(
        task=task,
        object_name=object_name or sequence.object_name or object_name_from_task(task),
        source="hoi",
        waypoints=shifted,
        image=np.asarray(sequence.rgb[start]),
        mask=mask_S,
        camera=camera,
        provenance={
            "sequence": sequence_name,
            "segment": [start, end],
            "image_frame": start,
            "waypoint_frames": frames[: len(shifted)],
            "contact_shift_px": shift.tolist(),
        },
    )
