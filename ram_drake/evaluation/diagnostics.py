"""Stage diagnostics of an episode, from the simulator's ground truth, after the fact (never fed to RAM).

For each stage of RAM, how far it was from the truth:
- retrieval: the retrieved record's task and object category, and whether they match the episode's;
- transfer: the 2D contact's distance to the target part's mask (the paper's DTM; the part is the
  handle or graspable part, and for a push the whole pushed body, a door or drawer with its handle) in the
  object-centric crop RAM perceives in (384 px on its longer side; `dtm_crop_px`) and in camera0's
  full image (`dtm_image_px`), and the angle between tau2D and the image of the part's true motion;
- lifting: the distance from c3D to the part's box (m) and the angle between tau3D and the part's true
  motion at the contact (deg): the joint's motion at the part for open / close in the task's sense,
  +z for a pickup;
- execution: whether a grasp was found (and IK solved), the grasp's distance to c3D and to the part,
  and the motion's outcome.
A failed episode names the first stage that went wrong (FAILURE_STAGES, in pipeline order).
The results are typed (EpisodeDiagnostics, one dataclass per stage); their JSON form, as result.json
and `simulate --json` hold it, is made by to_dict at the edge.

Every function takes a LIST of acceptable parts (TargetPart) and reports the nearest one, so a task
that accepts several parts (any drawer of a cabinet) needs no change here. Pixels are (u, v), u
right, v down; poses are 4x4 in monogram notation (X_WC: camera C in world W).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ram_drake.geometry import CameraIntrinsics, ImageCrop, invert_pose, project_points, transform_points
from ram_drake.tasks.part_mask import PartNotVisibleError, distance_to_mask, part_mask

# A contact within this many crop pixels of the part's mask is on the part (about 1 cm at camera0's
# distance to the objects in the 384 px object-centric crop).
CONTACT_TOLERANCE_PX = 5.0
CONTACT_TOLERANCE_M = 0.02  # m: c3D this close to the part's box is on the part
GRASP_TOLERANCE_M = 0.03  # m: a grasp (TCP) this close to the part's box holds the part
DIRECTION_TOLERANCE_DEG = 30.0  # a direction within this angle of the true motion is right
# Nm of external joint torque while the hand moves to the grasp that counts as hitting something on
# the way: the smallest of the joint collision thresholds libfranka's examples set (20, 20, 18, 18,
# 16, 14, 12 Nm), where a real Panda stops with a reflex (a free motion measures < 1 Nm here).
APPROACH_COLLISION_NM = 12.0
FAILURE_STAGES = ("perception", "retrieval", "transfer", "lifting", "grasp", "motion")
PROBE_LENGTH_M = 0.05  # m: a direction's image is that of the segment from a point to point + this


class DiagnosticsError(ValueError):
    """Diagnostics were asked of inconsistent inputs (no acceptable part, a bad motion kind)."""


@dataclass(frozen=True)
class TargetPart:
    """An acceptable target part: its box (pose X_WP, size in m) and how it truly moves.

    motion: "prismatic" (along axis_W), "revolute" (about axis_W through origin_W) or "lift" (+z);
    axis_W is the joint's opening sense, sign +1 for an open task, -1 for a close task.
    """

    name: str
    X_WP: np.ndarray  # (4, 4)
    size: tuple[float, float, float]  # m
    motion: str
    axis_W: np.ndarray  # (3,) unit
    origin_W: np.ndarray  # (3,) a point on a revolute joint's axis (unused otherwise)
    sign: float = 1.0

    def __post_init__(self) -> None:
        if self.motion not in ("prismatic", "revolute", "lift"):
            raise DiagnosticsError(f"part {self.name!r}: unknown motion {self.motion!r}")

    def nearest_point(self, p_W: np.ndarray) -> np.ndarray:
        """The point of the part's box nearest to p_W (p_W itself when inside)."""
        X_PW = invert_pose(self.X_WP)
        half = 0.5 * np.asarray(self.size, dtype=float)
        p_P = np.clip(transform_points(X_PW, np.asarray(p_W, dtype=float)), -half, half)
        return transform_points(self.X_WP, p_P)

    def distance(self, p_W: np.ndarray) -> float:
        """m from p_W to the part's box (0 inside)."""
        return float(np.linalg.norm(self.nearest_point(p_W) - np.asarray(p_W, dtype=float)))

    def motion_at(self, p_W: np.ndarray) -> np.ndarray:
        """The part's true unit motion (in the task's sense) at the box point nearest to p_W."""
        if self.motion == "lift":
            return np.array([0.0, 0.0, 1.0])
        axis = np.asarray(self.axis_W, dtype=float)
        if self.motion == "prismatic":
            return self.sign * axis / np.linalg.norm(axis)
        velocity = np.cross(axis, self.nearest_point(p_W) - np.asarray(self.origin_W, dtype=float))
        norm = np.linalg.norm(velocity)
        if norm < 1e-9:
            raise DiagnosticsError(f"part {self.name!r} lies on its own hinge: its motion is undefined")
        return self.sign * velocity / norm

    def mask(self, intrinsics: CameraIntrinsics, X_WC: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        """(H, W) bool: the pixels that see the part, occlusion from depth taken into account; the
        unoccluded silhouette when something (the arm) hides it entirely."""
        visible = part_mask(self.X_WP, self.size, intrinsics, X_WC, depth)
        return (
            visible if visible.any() or depth is None else part_mask(self.X_WP, self.size, intrinsics, X_WC)
        )


def target_part(
    obj, kind: str, X_WP: np.ndarray, target=None, size: tuple[float, float, float] | None = None
) -> TargetPart:
    """The TargetPart of an episode object (a tasks.objects.spec.ObjectSpec) whose part is at X_WP,
    for a task of `kind` ("open", "close" or "pickup"). target: which of the object's DoFs and handles
    (a tasks.objects.spec.Alternative; default its main joint and handle). size: the part's box
    (default the handle's)."""
    joint = obj.joint if target is None else target.joint
    handle = obj.description.handle if target is None else target.handle
    size = handle.size if size is None else size
    if kind == "pickup" or joint is None:
        up = np.array([0.0, 0.0, 1.0])
        return TargetPart(obj.model_instance, np.asarray(X_WP), size, "lift", up, np.zeros(3))
    if kind not in ("open", "close"):
        raise DiagnosticsError(f"unknown task kind {kind!r}: use open, close or pickup")
    R_WO = obj.X_WO.rotation().matrix()
    return TargetPart(
        f"{obj.model_instance}::{joint.name}",
        np.asarray(X_WP),
        size,
        joint.type,
        R_WO @ np.asarray(joint.axis_O, dtype=float),
        obj.X_WO.multiply(np.asarray(joint.origin_O, dtype=float)),
        1.0 if kind == "open" else -1.0,
    )


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg, 0..180) between two non-zero vectors of the same dimension."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cosine = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(float(np.clip(cosine, -1.0, 1.0))))


def image_direction(
    intrinsics: CameraIntrinsics, X_WC: np.ndarray, p_W: np.ndarray, direction_W: np.ndarray
) -> np.ndarray | None:
    """Unit image direction (u, v) of a world direction at p_W: the perspective image of the segment
    p_W -> p_W + PROBE_LENGTH_M direction (shortened to stay in front of the camera); None when that
    image is shorter than a pixel (a motion along the camera's ray)."""
    X_CW = invert_pose(X_WC)
    p_C = transform_points(X_CW, p_W)
    d_C = X_CW[:3, :3] @ np.asarray(direction_W, dtype=float)
    s = PROBE_LENGTH_M
    if p_C[2] + s * d_C[2] <= 1e-3:
        s = 0.5 * (p_C[2] - 1e-3) / max(-d_C[2], 1e-9)
    uv0, uv1 = project_points(intrinsics, np.stack([p_C, p_C + s * d_C]))
    delta = uv1 - uv0
    length = float(np.linalg.norm(delta))
    return delta / length if length >= 1.0 else None


@dataclass(frozen=True)
class SceneTruth:
    """What the simulator knows at the moment RAM perceives: camera0's view and the acceptable parts."""

    task: str
    category: str  # the episode's object category
    kind: str  # "open" | "close" | "pickup"
    parts: tuple[TargetPart, ...]
    intrinsics: CameraIntrinsics
    X_WC: np.ndarray
    depth: np.ndarray | None = None  # (H, W) m, camera0 (needed to diagnose perception)
    rgb: np.ndarray | None = None  # (H, W, 3) uint8, for the panel

    def __post_init__(self) -> None:
        if not self.parts:
            raise DiagnosticsError("diagnostics need at least one acceptable target part")


@dataclass(frozen=True)
class PerceivedAffordance:
    """What RAM perceived, in camera0's full-image pixels and its camera frame C."""

    record_id: str | None  # None: the affordance came from no memory record (random baseline)
    record_task: str | None
    record_object: str | None
    contact_uv: np.ndarray  # (2,) full image
    direction_uv: np.ndarray  # (2,) unit, full image
    waypoints_uv: np.ndarray  # (K, 2) transferred waypoints, full image
    inliers: np.ndarray  # (K,) bool
    contact_C: np.ndarray | None  # (3,) c3D
    direction_C: np.ndarray | None  # (3,) tau3D
    crop: ImageCrop

    @staticmethod
    def from_info(info: dict[str, Any]) -> PerceivedAffordance:
        """From a RAM WorldAffordance's info (ram_drake.systems.perception)."""
        crop = ImageCrop(*(int(value) for value in info["crop"]))
        return PerceivedAffordance(
            info["retrieved_record"],
            info["retrieved_task"],
            info["retrieved_object"],
            np.asarray(info["contact_2d"], dtype=float),
            np.asarray(info["direction_2d"], dtype=float),
            np.asarray(info["waypoints_2d"], dtype=float).reshape(-1, 2),
            np.asarray(info["inliers_2d"], dtype=bool),
            np.asarray(info["contact_3d_camera"], dtype=float),
            np.asarray(info["direction_3d_camera"], dtype=float),
            crop,
        )

    @staticmethod
    def from_result(crop: ImageCrop, result) -> PerceivedAffordance:
        """From a perception.pipeline.PerceptionResult computed in `crop` of the full image."""
        a2, a3, record = result.affordance_2d, result.affordance_3d, result.record
        direction = a2.direction_uv / np.array(crop.scale)
        return PerceivedAffordance(
            None if record is None else record.record_id,
            None if record is None else record.task,
            None if record is None else record.object_name,
            crop.from_crop(a2.contact_uv),
            direction / np.linalg.norm(direction),
            crop.from_crop(a2.waypoints_uv),
            np.asarray(a2.inliers, dtype=bool),
            None if a3 is None else np.asarray(a3.contact_C, dtype=float),
            None if a3 is None else np.asarray(a3.direction_C, dtype=float),
            crop,
        )


@dataclass(frozen=True)
class RetrievalDiagnostics:
    """The retrieved record and whether its task and object match the episode's (None: no record)."""

    record: str | None
    record_task: str | None
    record_object: str | None
    task_match: bool | None
    object_match: bool | None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TransferDiagnostics:
    """The 2D contact's distance to the nearest acceptable part's mask (px) and tau2D's angle to the
    image of the part's true motion (None: that motion runs along the camera's ray)."""

    part: str
    dtm_crop_px: float
    dtm_image_px: float
    contact_on_part: bool
    direction_2d_error_deg: float | None
    direction_2d_right: bool
    true_direction_2d: tuple[float, float] | None

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["true_direction_2d"] = None if self.true_direction_2d is None else list(self.true_direction_2d)
        return data


@dataclass(frozen=True)
class LiftingDiagnostics:
    """c3D's distance to the part's box (m) and tau3D's angle to its true motion; None (and left out
    of the JSON form) when perception stopped in 2D."""

    part: str
    contact_to_part_m: float | None = None
    contact_on_part: bool | None = None
    direction_error_deg: float | None = None
    direction_right: bool | None = None
    true_direction_world: tuple[float, float, float] | None = None

    @property
    def lifted(self) -> bool:
        return self.contact_to_part_m is not None

    def to_dict(self) -> dict[str, Any]:
        if not self.lifted:
            return {"part": self.part}
        data = dataclasses.asdict(self)
        data["true_direction_world"] = list(self.true_direction_world)
        return data


@dataclass(frozen=True)
class PerceptionDiagnostics:
    """Retrieval, transfer and lifting against the truth."""

    retrieval: RetrievalDiagnostics
    transfer: TransferDiagnostics
    lifting: LiftingDiagnostics

    def to_dict(self) -> dict[str, Any]:
        return {
            "retrieval": self.retrieval.to_dict(),
            "transfer": self.transfer.to_dict(),
            "lifting": self.lifting.to_dict(),
        }


@dataclass(frozen=True)
class PerceptionFailure:
    """Perception raised (the sequencer's reason, "perception: ...")."""

    error: str

    def to_dict(self) -> dict[str, Any]:
        return {"error": self.error}


@dataclass(frozen=True)
class GraspDiagnostics:
    """Whether a plan was found and, if so, how it was reached and how far its TCP lies from c3D and
    the part; if not, whether IK was what failed (None: no candidate at all) and the planner's reason.
    Fields that do not apply are None and left out of the JSON form."""

    found: bool
    ik: bool | None
    kind: str | None = None  # the candidate's kind ("antipodal", "enclosing") or the plan's contact
    candidates_tried: int | None = None
    distance_to_contact_m: float | None = None
    distance_to_part_m: float | None = None
    on_part: bool | None = None
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        if self.found:
            keys = (
                "found",
                "ik",
                "kind",
                "candidates_tried",
                "distance_to_contact_m",
                "distance_to_part_m",
                "on_part",
            )
        else:
            keys = ("found", "ik", "reason")
        return {key: getattr(self, key) for key in keys}


@dataclass(frozen=True)
class MotionDiagnostics:
    """The sequencer's final phase and reason, the task's success, the DoF's last value and the
    largest external joint torque on the way to the grasp (None without a plan)."""

    phase: str
    reason: str
    success: bool
    reached_post_contact: bool
    dof_value: float | None
    approach_torque_nm: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ExecutionDiagnostics:
    grasp: GraspDiagnostics
    motion: MotionDiagnostics

    def to_dict(self) -> dict[str, Any]:
        return {"grasp": self.grasp.to_dict(), "motion": self.motion.to_dict()}


@dataclass(frozen=True)
class EpisodeDiagnostics:
    """Every stage of an episode against the truth, and the first that went wrong (FAILURE_STAGES; None
    on success). perception: None for an affordance that was not perceived (the oracle)."""

    perception: PerceptionDiagnostics | PerceptionFailure | None
    execution: ExecutionDiagnostics
    failed_stage: str | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (result.json, `simulate --json`)."""
        return {
            "perception": None if self.perception is None else self.perception.to_dict(),
            "execution": self.execution.to_dict(),
            "failed_stage": self.failed_stage,
        }


def contact_distance_to_parts(
    contact_uv: np.ndarray,
    parts: Sequence[TargetPart],
    intrinsics: CameraIntrinsics,
    X_WC: np.ndarray,
    depth: np.ndarray | None,
) -> tuple[float, int]:
    """(DTM in pixels of `intrinsics`' image, index of the nearest part) for a 2D contact: the
    distance from the contact's pixel (uv rounded) to the nearest pixel of a part's mask."""
    contact_uv = np.round(np.asarray(contact_uv, dtype=float))
    distances = []
    for part in parts:
        try:
            distances.append(distance_to_mask(contact_uv, part.mask(intrinsics, X_WC, depth)))
        except PartNotVisibleError:
            distances.append(math.inf)
    index = int(np.argmin(distances))
    return float(distances[index]), index


def perception_diagnostics(perceived: PerceivedAffordance, truth: SceneTruth) -> PerceptionDiagnostics:
    """Retrieval, transfer and lifting against the truth (see the module docstring)."""
    if truth.depth is None:
        raise DiagnosticsError("diagnosing perception needs the scene's depth image (render=True)")
    crop = perceived.crop
    crop_intrinsics = crop.intrinsics(truth.intrinsics)
    crop_depth = crop.apply(truth.depth.astype(np.float32), nearest=True)
    dtm_crop, crop_index = contact_distance_to_parts(
        crop.to_crop(perceived.contact_uv), truth.parts, crop_intrinsics, truth.X_WC, crop_depth
    )
    dtm_image, _ = contact_distance_to_parts(
        perceived.contact_uv, truth.parts, truth.intrinsics, truth.X_WC, truth.depth
    )
    retrieved = perceived.record_id is not None  # False: a source without a memory (random)
    retrieval = RetrievalDiagnostics(
        perceived.record_id,
        perceived.record_task,
        perceived.record_object,
        perceived.record_task == truth.task if retrieved else None,
        perceived.record_object == truth.category if retrieved else None,
    )
    if perceived.contact_C is not None:
        p_W = transform_points(truth.X_WC, perceived.contact_C)
        part_index = int(np.argmin([part.distance(p_W) for part in truth.parts]))
    else:  # 2D only: the part nearest in the crop, at its point nearest the camera ray's centre
        part_index = crop_index
        p_W = truth.parts[part_index].X_WP[:3, 3]
    part = truth.parts[part_index]
    motion_W = part.motion_at(p_W)
    on_part_W = part.nearest_point(p_W)
    # The true motion's image (none for a motion along the camera's ray: then tau2D cannot be wrong).
    true_uv = image_direction(truth.intrinsics, truth.X_WC, on_part_W, motion_W)
    direction_2d_error = None if true_uv is None else angle_deg(perceived.direction_uv, true_uv)
    transfer = TransferDiagnostics(
        part.name,
        dtm_crop,
        dtm_image,
        bool(dtm_crop <= CONTACT_TOLERANCE_PX),
        direction_2d_error,
        bool(direction_2d_error is None or direction_2d_error <= DIRECTION_TOLERANCE_DEG),
        None if true_uv is None else tuple(float(x) for x in true_uv),
    )
    lifting = LiftingDiagnostics(part.name)
    if perceived.contact_C is not None:
        direction_W = truth.X_WC[:3, :3] @ perceived.direction_C
        distance = part.distance(p_W)
        error = angle_deg(direction_W, motion_W)
        lifting = LiftingDiagnostics(
            part.name,
            float(distance),
            bool(distance <= CONTACT_TOLERANCE_M),
            error,
            bool(error <= DIRECTION_TOLERANCE_DEG),
            tuple(float(x) for x in motion_W),
        )
    return PerceptionDiagnostics(retrieval, transfer, lifting)


def execution_diagnostics(
    status, parts: Sequence[TargetPart], success: bool, dof_value: float | None = None
) -> ExecutionDiagnostics:
    """Grasp and motion from the sequencer's final status (a systems.sequencer.SequencerStatus)."""
    plan, affordance, reason = status.plan, status.affordance, status.reason
    if plan is not None:
        p_WG = np.asarray(plan.X_WG_grasp)[:3, 3]
        to_part = min(part.distance(p_WG) for part in parts)
        grasp = GraspDiagnostics(
            found=True,
            ik=True,
            kind=plan.candidate.kind if plan.candidate is not None else plan.contact,
            candidates_tried=int(plan.candidates_tried),
            distance_to_contact_m=float(np.linalg.norm(p_WG - affordance.p_WC)),
            distance_to_part_m=float(to_part),
            on_part=bool(to_part <= GRASP_TOLERANCE_M),
        )
    else:
        # The planner says whether it found no candidate or found some that IK could not reach.
        grasp = GraspDiagnostics(found=False, ik=False if "reachable" in reason else None, reason=reason)
    phases = [phase for _, phase in status.history]
    motion = MotionDiagnostics(
        status.phase.value,
        reason,
        bool(success),
        "post_contact" in phases,
        None if dof_value is None else float(dof_value),
        status.details.get("approach_torque_nm"),
    )
    return ExecutionDiagnostics(grasp, motion)


def first_failed_stage(
    success: bool,
    perception: PerceptionDiagnostics | PerceptionFailure | None,
    execution: ExecutionDiagnostics | None,
) -> str | None:
    """The first stage (FAILURE_STAGES order) that went wrong in a failed episode; None on success.

    perception: perception_diagnostics' result, a PerceptionFailure when perception raised, or None
    (an oracle episode). A stage is wrong when it is off the truth by more than the tolerances above
    and, for transfer, when lifting did not bring that figure back within them.
    """
    if success:
        return None
    if isinstance(perception, PerceptionFailure):
        return "perception"
    if perception is not None:
        retrieval, transfer, lifting = perception.retrieval, perception.transfer, perception.lifting
        retrieved = retrieval.task_match is not None  # None: no record was retrieved (random)
        if retrieved and not (retrieval.task_match and retrieval.object_match):
            return "retrieval"
        lifted = lifting.lifted  # False: not lifted (no depth), judged in 2D alone
        # A transfer error counts where lifting did not repair it: lifting picks tau3D among surface
        # normals by their image angle to tau2D, so a 2D direction 40-70 deg off can still lift right.
        contact_wrong = not transfer.contact_on_part and not (lifted and lifting.contact_on_part)
        direction_wrong = not transfer.direction_2d_right and not (lifted and lifting.direction_right)
        if contact_wrong or direction_wrong:
            return "transfer"
        if lifted and not (lifting.contact_on_part and lifting.direction_right):
            return "lifting"
    if execution is not None:
        grasp, motion = execution.grasp, execution.motion
        if not grasp.found or not grasp.on_part:
            return "grasp"
        if motion.phase == "failed" and not motion.reached_post_contact:
            return "grasp"  # the approach failed or the hand closed on nothing
    return "motion"


def summary_row(diagnostics: EpisodeDiagnostics) -> dict[str, Any]:
    """The flat figures a benchmark row keeps of an episode's diagnostics (None where absent)."""
    perception, grasp = diagnostics.perception, diagnostics.execution.grasp
    motion = diagnostics.execution.motion
    perceived = perception if isinstance(perception, PerceptionDiagnostics) else None
    retrieval = None if perceived is None else perceived.retrieval
    transfer = None if perceived is None else perceived.transfer
    lifting = None if perceived is None else perceived.lifting
    return {
        "failed_stage": diagnostics.failed_stage,
        "perception_error": perception.error if isinstance(perception, PerceptionFailure) else None,
        "record": None if retrieval is None else retrieval.record,
        "task_match": None if retrieval is None else retrieval.task_match,
        "object_match": None if retrieval is None else retrieval.object_match,
        "dtm_crop_px": None if transfer is None else transfer.dtm_crop_px,
        "direction_2d_error_deg": None if transfer is None else transfer.direction_2d_error_deg,
        "contact_to_part_m": None if lifting is None else lifting.contact_to_part_m,
        "direction_error_deg": None if lifting is None else lifting.direction_error_deg,
        "grasp_found": grasp.found,
        "grasp_to_contact_m": grasp.distance_to_contact_m,
        "grasp_to_part_m": grasp.distance_to_part_m,
        "approach_torque_nm": motion.approach_torque_nm,
    }


def summarise_rows(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-task medians and rates over summary_row()s, each with the episode's "task" added.

    Returns {task: {episodes, median_dtm_crop_px, median_contact_to_part_m, median_direction_error_deg,
    contact_on_part_rate, direction_right_rate, failed_stages {stage: count}, approach_collisions}}
    (rates in %, medians over the episodes that have the figure; None when none has it;
    approach_collisions: episodes with approach_torque_nm >= APPROACH_COLLISION_NM).
    """
    tasks: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        tasks.setdefault(row["task"], []).append(row)
    return {task: _summarise_task(task_rows) for task, task_rows in tasks.items()}


def _summarise_task(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def values(key: str) -> list[float]:
        return [float(row[key]) for row in rows if row.get(key) is not None and math.isfinite(row[key])]

    def median(key: str) -> float | None:
        found = values(key)
        return float(np.median(found)) if found else None

    def rate(key: str, limit: float) -> float | None:
        found = [row[key] for row in rows if row.get(key) is not None]
        return 100.0 * sum(value <= limit for value in found) / len(found) if found else None

    torques = values("approach_torque_nm")
    stages: dict[str, int] = {}
    for row in rows:
        if row.get("failed_stage"):
            stages[row["failed_stage"]] = stages.get(row["failed_stage"], 0) + 1
    return {
        "episodes": len(rows),
        "median_dtm_crop_px": median("dtm_crop_px"),
        "median_contact_to_part_m": median("contact_to_part_m"),
        "median_direction_error_deg": median("direction_error_deg"),
        "contact_on_part_rate": rate("dtm_crop_px", CONTACT_TOLERANCE_PX),
        "direction_right_rate": rate("direction_error_deg", DIRECTION_TOLERANCE_DEG),
        "failed_stages": stages,
        # episodes whose arm hit something on its way to the grasp (None: none reported the torque)
        "approach_collisions": sum(t >= APPROACH_COLLISION_NM for t in torques) if torques else None,
    }


def episode_parts(episode, plant, plant_context) -> list[TargetPart]:
    """The acceptable target parts of a tasks.episode.Episode as simulated now: its target's part, and
    for an Open task of a chest of drawers every drawer's handle (Episode.acceptable_targets). A
    Close task pushes: its part is the box around the pushed body's collision geometry (the door or
    the drawer, handle included), wherever on it the push lands."""
    parts = []
    for target in episode.acceptable_targets():
        if episode.task.kind == "close":
            instance = plant.GetModelInstanceByName(episode.target.model_instance)
            body = plant.GetBodyByName(target.handle.body, instance)
            X_WP, size = body_box(plant, plant_context, body)
        else:
            X_WP, size = episode.handle_pose(plant, plant_context, target.handle), None
        parts.append(target_part(episode.target, episode.task.kind, X_WP, target, size))
    return parts


def body_box(plant, plant_context, body) -> tuple[np.ndarray, tuple[float, float, float]]:
    """(X_WP, size): the box, aligned with the body's frame, around its collision boxes, cylinders
    and spheres as simulated now."""
    from pydrake.geometry import Box, Cylinder, Sphere

    inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    corners = []
    for geometry in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(geometry)
        if isinstance(shape, Box):
            half = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
        elif isinstance(shape, Cylinder):
            half = np.array([shape.radius(), shape.radius(), 0.5 * shape.length()])
        elif isinstance(shape, Sphere):
            half = np.full(3, shape.radius())
        else:
            continue
        corners.append(transform_points(inspector.GetPoseInFrame(geometry).GetAsMatrix4(), signs * half))
    if not corners:
        raise DiagnosticsError(f"body {body.name()!r} has no box, cylinder or sphere collision geometry")
    corners = np.concatenate(corners)
    low, high = corners.min(axis=0), corners.max(axis=0)
    X_BP = np.eye(4)
    X_BP[:3, 3] = 0.5 * (low + high)
    X_WB = plant.EvalBodyPoseInWorld(plant_context, body).GetAsMatrix4()
    return X_WB @ X_BP, tuple(float(v) for v in high - low)


def capture_scene_truth(run, camera: str = "camera0", render: bool = True) -> SceneTruth:
    """The truth of a prepared episode (an evaluation.episode.TaskEpisodeRun) in its current state:
    the acceptable parts, and with render=True camera0's depth and colour images."""
    from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world

    config = run.scenario.cameras[camera]
    parts = episode_parts(run.episode, run.plant, run.plant.GetMyContextFromRoot(run.context))
    depth = rgb = None
    if render:
        depth = np.asarray(run.station_output(f"{camera}.depth_image").data, dtype=np.float32)[:, :, 0].copy()
        rgb = np.asarray(run.station_output(f"{camera}.rgb_image").data)[:, :, :3].copy()
    return SceneTruth(
        run.task.name,
        run.task.category,
        run.task.kind,
        tuple(parts),
        camera_intrinsics(config),
        camera_pose_in_world(config),
        depth,
        rgb,
    )


def episode_diagnostics(
    truth: SceneTruth, status, success: bool, dof_value: float | None
) -> EpisodeDiagnostics:
    """Every stage's diagnostics for a finished episode, and the first stage that went wrong.

    truth: capture_scene_truth() from before the episode ran (with images for a RAM episode);
    status: the sequencer's final SequencerStatus. Perception is diagnosed when the affordance came
    from RAM (its info names a retrieved record) or RAM's perception raised.
    """
    perception = None
    affordance = status.affordance
    if affordance is not None and "retrieved_record" in affordance.info:
        perception = perception_diagnostics(PerceivedAffordance.from_info(affordance.info), truth)
    elif status.reason.startswith("perception:"):
        perception = PerceptionFailure(status.reason)
    execution = execution_diagnostics(status, truth.parts, success, dof_value)
    return EpisodeDiagnostics(perception, execution, first_failed_stage(success, perception, execution))


def panel_image(
    record_image: np.ndarray,
    record_waypoints: np.ndarray,
    perceived: PerceivedAffordance,
    truth: SceneTruth,
    diagnostics: PerceptionDiagnostics,
):
    """The perception panel (a PIL image): the retrieved record with its waypoints beside the target
    crop with the transferred waypoints, c2D, tau2D, and the true part's outline and motion."""
    from ram_drake.perception.visualization import affordance_panel

    if truth.rgb is None or truth.depth is None:
        raise DiagnosticsError("the perception panel needs the scene's images (render=True)")
    crop = perceived.crop
    crop_intrinsics = crop.intrinsics(truth.intrinsics)
    names = [part.name for part in truth.parts]
    retrieval, transfer, lifting = diagnostics.retrieval, diagnostics.transfer, diagnostics.lifting
    part = truth.parts[names.index(transfer.part)]
    mask = part.mask(crop_intrinsics, truth.X_WC, crop.apply(truth.depth.astype(np.float32), nearest=True))
    contact_uv = crop.to_crop(perceived.contact_uv)
    true_uv = transfer.true_direction_2d
    if true_uv is not None:
        true_uv = np.asarray(true_uv) * np.array(crop.scale)
        true_uv /= np.linalg.norm(true_uv)
    direction_uv = perceived.direction_uv * np.array(crop.scale)
    lines = [
        f"record {retrieval.record} ({retrieval.record_task}, {retrieval.record_object}): "
        f"task {'ok' if retrieval.task_match else 'WRONG'}, object "
        f"{'ok' if retrieval.object_match else 'WRONG'}",
        f"DTM {transfer.dtm_crop_px:.1f} px (crop), 2D direction off by "
        f"{_degrees(transfer.direction_2d_error_deg)}",
    ]
    if lifting.lifted:
        lines.append(
            f"c3D {100 * lifting.contact_to_part_m:.1f} cm from the part, tau3D off by "
            f"{_degrees(lifting.direction_error_deg)} (magenta: truth)"
        )
    return affordance_panel(
        record_image,
        record_waypoints,
        crop.apply(truth.rgb),
        crop.to_crop(perceived.waypoints_uv),
        perceived.inliers,
        contact_uv,
        direction_uv / np.linalg.norm(direction_uv),
        part_mask=mask,
        true_direction_uv=true_uv,
        caption="\n".join(lines),
    )


def write_diagnostics_panel(
    path, store, info: dict[str, Any], truth: SceneTruth, diagnostics: PerceptionDiagnostics
):
    """Write panel_image() of a RAM episode (its affordance's info and perception diagnostics) as
    PNG to path; store: the MemoryStore holding the retrieved record. Returns the path."""
    perceived = PerceivedAffordance.from_info(info)
    record = store.get(perceived.record_id)
    panel_image(store.load_image(record), record.waypoints, perceived, truth, diagnostics).save(path)
    return path


def _degrees(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f} deg"
