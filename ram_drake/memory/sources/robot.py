"""Robot episodes (DROID-like) -> affordance records, as in RAM's appendix "Robotic Data".

Episode format: one .npz file per episode (write one with `save_robot_episode`) holding

    rgb          (T, H, W, 3) uint8   frames of one camera, RGB
    K            (3, 3) float         that camera's intrinsic matrix, pixels
    X_WC         (4, 4) or (T, 4, 4)  pose of the camera C in the world W (fixed, or per step), metres
    p_WE         (T, 3) float         end-effector (grasp centre) position in W per step, metres
    gripper      (T,) float           gripper closedness per step in [0, 1]: 0 open, 1 closed (DROID's
                                      gripper_position); a width would need converting first
    object_mask  (H, W) or (T, H, W)  bool, the manipulated object's pixels (one mask for a static
                                      camera and an object still until contact, or one per frame)
    instruction  str                  the episode's language instruction
    task         str, optional        canonical task name for the memory ("open the drawer"); default:
                                      the instruction
    object_name  str, optional        default: extracted from the task text ("drawer")
    robot_mask   (T, H, W) bool, optional   the robot's pixels per frame (e.g. a simulator's label
                                      image), used to decide whether the object is obscured

Optional proprioception and commands, for policy learning (`ram-drake export lerobot`); files
without them (older recordings) still load and still become records:

    time           (T,) float, optional      sample times, s, strictly increasing
    q              (T, N) float, optional    measured joint positions, rad (N joints: 7 for the Panda)
    dq             (T, N) float, optional    measured joint velocities, rad/s
    tau_commanded  (T, N) float, optional    joint torques commanded at each step, Nm (what the
                                      controller sent; gravity is compensated by the robot)
    hand_width     (T,) float, optional      measured finger opening, m
    tau_external   (T, N) float, optional    estimated external joint torques, Nm (libfranka's
                                      tau_ext_hat_filtered; a simulator's contact forces on the joints)

An object mask is required: retrieval compares object-centric images and their masked dense features,
and no stand-in (a box around the trajectory, the whole image) is good enough for that. Segment the
first frames of a real episode (any segmenter, or by hand) and store the mask in the file.

Extraction (`extract_robot_record`):
- contact step k: the first step at which the gripper goes from open to closed (closedness crosses
  `close_threshold` upwards); the contact is p_WE[k]. A push closes the hand on nothing first and
  touches the object later: when the episode has hand_width and the closed hand's opening falls
  below `push_width`, k is the first step from the closing on at which the hand is seen to touch
  (where the fingertips meet the surface, not where they waited in front of it): an external joint
  torque differs from its value at the closing (the hand in free space) by `contact_torque`
  (tau_external), or the object has moved: more than `moved_fraction` of its mask's pixels changed
  since the closing, counting only pixels the robot covers in neither frame (per-frame object_mask).
  A light door knocked by the fingertips swings ahead of them: the torque is an impulse a 0.2 s
  sample misses (in simulation 8 of 10 samples read zero), the door's motion is not;
- post-contact trajectory: the end-effector positions after k while the gripper stays closed, skipping
  the steps in which it does not move yet (the fingers closing), up to `horizon_steps` moving steps,
  ending early once it stays still (< `still_distance` per step) for `still_steps` consecutive steps;
- image I_S: the first frame t <= k in which the object is visible (non-empty mask) and not obscured by
  the robot: with a robot mask, at most `max_occluded_fraction` of the object's pixels are robot
  pixels; without one, the projected end-effector is farther than `occlusion_radius_px` from the
  object mask. If every frame is obscured, frame 0 (provenance says so);
- every position is projected into frame I_S with K and X_WC at that frame; the trajectory is cut
  where it leaves the image or passes behind the camera.
Bad episodes raise SourceDataError with the reason: no open-to-closed gripper transition, NaN poses,
a camera pose that is not rigid, a contact behind the camera or outside the image, an empty object
mask, an end-effector that never moves after the grasp, a push that never touches anything.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ram_drake.geometry import CameraIntrinsics, invert_pose, transform_points
from ram_drake.memory.object_names import object_name_from_task
from ram_drake.memory.record import CameraInfo
from ram_drake.memory.sources.extraction import (
    ExtractedRecord,
    SourceDataError,
    intrinsics_from_K,
    load_npz_fields,
    save_npz_fields,
    waypoints_until_image_exit,
)

_REQUIRED_KEYS = ("rgb", "K", "X_WC", "p_WE", "gripper", "object_mask", "instruction")
_OPTIONAL_KEYS = (
    "task",
    "object_name",
    "robot_mask",
    "time",
    "q",
    "dq",
    "tau_commanded",
    "hand_width",
    "tau_external",
)
_TEXT_KEYS = ("instruction", "task", "object_name")


@dataclass(frozen=True)
class RobotEpisode:
    """One episode in the format of the module docstring (arrays as documented there)."""

    rgb: np.ndarray
    K: np.ndarray
    X_WC: np.ndarray
    p_WE: np.ndarray
    gripper: np.ndarray
    object_mask: np.ndarray
    instruction: str
    task: str | None = None
    object_name: str | None = None
    robot_mask: np.ndarray | None = None
    time: np.ndarray | None = None
    q: np.ndarray | None = None
    dq: np.ndarray | None = None
    tau_commanded: np.ndarray | None = None
    hand_width: np.ndarray | None = None
    tau_external: np.ndarray | None = None

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        if rgb.ndim != 4 or rgb.shape[3] != 3 or rgb.dtype != np.uint8 or rgb.shape[0] == 0:
            raise SourceDataError(f"rgb must be (T, H, W, 3) uint8 frames, got {rgb.shape} {rgb.dtype}")
        steps, height, width = rgb.shape[:3]
        shapes = {
            "K": ((3, 3),),
            "X_WC": ((4, 4), (steps, 4, 4)),
            "p_WE": ((steps, 3),),
            "gripper": ((steps,),),
            "object_mask": ((height, width), (steps, height, width)),
        }
        if self.robot_mask is not None:
            shapes["robot_mask"] = ((steps, height, width),)
        for name in ("time", "hand_width"):
            if getattr(self, name) is not None:
                shapes[name] = ((steps,),)
        if self.q is not None:
            q_shape = np.shape(self.q)
            if len(q_shape) != 2 or q_shape[0] != steps or q_shape[1] == 0:
                raise SourceDataError(f"q must have shape (T, N) = ({steps}, joints), got {q_shape}")
            for name in ("dq", "tau_commanded", "tau_external"):
                if getattr(self, name) is not None:
                    shapes[name] = (q_shape,)
        for name, allowed in shapes.items():
            shape = np.shape(getattr(self, name))
            if shape not in allowed:
                expected = " or ".join(str(s) for s in allowed)
                raise SourceDataError(f"{name} must have shape {expected} for {steps} frames, got {shape}")
        if not str(self.instruction).strip():
            raise SourceDataError("instruction is empty")
        if any(getattr(self, name) is not None for name in ("dq", "tau_commanded", "tau_external")):
            if self.q is None:
                raise SourceDataError(
                    "dq, tau_commanded and tau_external need q (the joint positions they belong to)"
                )
        for name in ("time", "q", "dq", "tau_commanded", "hand_width", "tau_external"):
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(np.asarray(value, dtype=float))):
                raise SourceDataError(f"{name} contains NaN or inf")
        if self.time is not None and np.any(np.diff(np.asarray(self.time, dtype=float)) <= 0):
            raise SourceDataError("time must increase strictly from step to step")

    @property
    def steps(self) -> int:
        return self.rgb.shape[0]

    def intrinsics(self) -> CameraIntrinsics:
        return intrinsics_from_K(self.K, self.rgb.shape[2], self.rgb.shape[1])

    def X_WC_at(self, step: int) -> np.ndarray:
        X_WC = np.asarray(self.X_WC, dtype=float)
        return X_WC if X_WC.ndim == 2 else X_WC[step]

    def object_mask_at(self, step: int) -> np.ndarray:
        mask = np.asarray(self.object_mask).astype(bool)
        return mask if mask.ndim == 2 else mask[step]


@dataclass(frozen=True)
class RobotExtractionSettings:
    close_threshold: float = 0.5  # gripper closedness above which it counts as closed, in [0, 1]
    horizon_steps: int = 10  # post-contact moving steps kept (the paper's "next 10 time steps")
    still_distance: float = 0.002  # m per step under which the end-effector counts as still
    still_steps: int = 2  # consecutive still steps (after moving) that end the trajectory
    occlusion_radius_px: float = 8.0  # without a robot mask: end-effector this close to the mask obscures
    max_occluded_fraction: float = 0.02  # with a robot mask: fraction of object pixels the robot may cover
    push_width: float = 0.005  # m: a closed hand narrower than this holds nothing (a push)
    # Nm of external joint torque, beyond its value in free space, that means the hand touches: a
    # light drawer pushed in gives 0.3-0.8 Nm in simulation; a real Panda's estimate
    # (tau_ext_hat_filtered) drifts by a few tenths of a Nm while moving: set about 1 Nm there.
    contact_torque: float = 0.2
    moved_fraction: float = 0.002  # of the object's mask pixels changed: the object moved (pushed)


def load_robot_episode(path: str | os.PathLike) -> RobotEpisode:
    """Read an episode .npz (format in the module docstring); SourceDataError names what is wrong."""
    data = load_npz_fields(path, "robot episode", "episode", _REQUIRED_KEYS, _OPTIONAL_KEYS, _TEXT_KEYS)
    try:
        return RobotEpisode(**data)
    except SourceDataError as error:
        raise SourceDataError(f"{path}: {error}") from None


def save_robot_episode(path: str | os.PathLike, episode: RobotEpisode) -> None:
    """Write an episode in the format of the module docstring (e.g. from a simulated expert)."""
    save_npz_fields(path, episode, _REQUIRED_KEYS + _OPTIONAL_KEYS)


def contact_step(gripper: np.ndarray, close_threshold: float) -> int:
    """The first step at which the gripper goes from open to closed."""
    closed = np.asarray(gripper) >= close_threshold
    closing = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1
    if len(closing) == 0:
        state = "is closed throughout" if closed.all() else "never closes"
        raise SourceDataError(f"the gripper {state}: no open-to-closed transition gives a contact step")
    return int(closing[0])


def push_contact_step(episode: RobotEpisode, k: int, settings: RobotExtractionSettings) -> int:
    """For a push (the hand closed on nothing at step k), the first step from k on at which the hand
    touches the object (module docstring); k itself for a grasp or without the signals to tell."""
    per_frame_mask = np.ndim(episode.object_mask) == 3
    if episode.hand_width is None or (episode.tau_external is None and not per_frame_mask):
        return k
    closed = np.asarray(episode.gripper, dtype=float) >= settings.close_threshold
    end = k + 1
    while end < len(closed) and closed[end]:
        end += 1
    if np.min(np.asarray(episode.hand_width, dtype=float)[k:end]) >= settings.push_width:
        return k  # the hand closed on something: a grasp
    touches = []
    if episode.tau_external is not None:
        tau_external = np.asarray(episode.tau_external, dtype=float)
        change = np.max(np.abs(tau_external[k:end] - tau_external[k]), axis=1)
        felt = np.flatnonzero(change >= settings.contact_torque)
        if len(felt):
            touches.append(k + int(felt[0]))
    if per_frame_mask and (moved := _first_motion(episode, k, end, settings.moved_fraction)) is not None:
        touches.append(moved)
    if not touches:
        raise SourceDataError(
            f"the hand closed on nothing at step {k} (a push) but while it stayed closed no external "
            f"torque changed by {settings.contact_torque} Nm and the object did not move: it never "
            "touched the object"
        )
    return min(touches)


def _first_motion(episode: RobotEpisode, k: int, end: int, fraction: float) -> int | None:
    """The first step in (k, end) whose object mask differs from step k's in more than `fraction`
    of its pixels, among those the robot covers in neither frame; None if the object stays still."""
    base = episode.object_mask_at(k)
    robot = np.zeros_like(base) if episode.robot_mask is None else np.asarray(episode.robot_mask, bool)
    threshold = fraction * max(int(base.sum()), 1)
    for t in range(k + 1, end):
        hidden = (robot[k] | robot[t]) if robot.ndim == 3 else robot
        if int(((episode.object_mask_at(t) ^ base) & ~hidden).sum()) > threshold:
            return t
    return None


def post_contact_steps(
    p_WE: np.ndarray, closed: np.ndarray, k: int, settings: RobotExtractionSettings
) -> list[int]:
    """Steps of the post-contact trajectory, starting with the contact step k (module docstring)."""
    steps = [k]
    moving, still_run = False, 0
    for t in range(k + 1, len(p_WE)):
        if not closed[t]:
            break  # released
        if np.linalg.norm(p_WE[t] - p_WE[t - 1]) < settings.still_distance:
            still_run += 1
            if moving and still_run >= settings.still_steps:
                break
            continue
        moving, still_run = True, 0
        steps.append(t)
        if len(steps) > settings.horizon_steps:
            break
    return steps


def project_into_camera(intrinsics: CameraIntrinsics, X_WC: np.ndarray, p_W: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of world points; NaN rows for points on or behind the image plane."""
    p_C = transform_points(invert_pose(X_WC), np.atleast_2d(p_W))
    uv = np.full((len(p_C), 2), np.nan)
    in_front = p_C[:, 2] > 1e-9
    uv[in_front, 0] = intrinsics.fx * p_C[in_front, 0] / p_C[in_front, 2] + intrinsics.cx
    uv[in_front, 1] = intrinsics.fy * p_C[in_front, 1] / p_C[in_front, 2] + intrinsics.cy
    return uv


def first_unobscured_frame(
    episode: RobotEpisode, intrinsics: CameraIntrinsics, last: int, settings: RobotExtractionSettings
) -> tuple[int, bool]:
    """(frame, True) for the first frame <= last whose object is visible and unobscured, else
    (the first frame with a visible object, False)."""
    first_visible = None
    for t in range(last + 1):
        mask = episode.object_mask_at(t)
        area = int(mask.sum())
        if area == 0:
            continue
        if first_visible is None:
            first_visible = t
        if episode.robot_mask is not None:
            covered = int((np.asarray(episode.robot_mask[t], bool) & mask).sum())
            obscured = covered > settings.max_occluded_fraction * area
        else:
            uv_E = project_into_camera(intrinsics, episode.X_WC_at(t), episode.p_WE[t])[0]
            obscured = _near_mask(mask, uv_E, settings.occlusion_radius_px)
        if not obscured:
            return t, True
    if first_visible is None:
        raise SourceDataError(f"the object mask is empty in every frame up to the contact step {last}")
    return first_visible, False


def _near_mask(mask: np.ndarray, uv: np.ndarray, radius: float) -> bool:
    """Whether a mask pixel lies within `radius` pixels of uv (False for NaN uv: behind the camera)."""
    if not np.all(np.isfinite(uv)):
        return False
    v, u = np.nonzero(mask)
    return bool(np.any((u - uv[0]) ** 2 + (v - uv[1]) ** 2 <= radius**2))


def _check_rigid(X_WC: np.ndarray) -> None:
    if not np.all(np.isfinite(X_WC)):
        raise SourceDataError("X_WC contains NaN or inf")
    R = X_WC[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.isclose(np.linalg.det(R), 1.0, atol=1e-6)):
        raise SourceDataError("X_WC is not a rigid transform (its rotation block is not orthonormal)")
    if not np.allclose(X_WC[3], [0.0, 0.0, 0.0, 1.0]):
        raise SourceDataError("X_WC's last row must be [0, 0, 0, 1]")


def extract_robot_record(
    episode: RobotEpisode,
    settings: RobotExtractionSettings = RobotExtractionSettings(),
    episode_name: str = "episode",
    task: str | None = None,
    object_name: str | None = None,
) -> ExtractedRecord:
    """Turn one robot episode into a record (module docstring); SourceDataError says why it cannot.

    task / object_name override the episode's own (then its instruction / the name in the task text).
    """
    p_WE = np.asarray(episode.p_WE, dtype=float)
    gripper = np.asarray(episode.gripper, dtype=float)
    bad_steps = np.flatnonzero(~np.all(np.isfinite(p_WE), axis=1) | ~np.isfinite(gripper))
    if len(bad_steps):
        raise SourceDataError(
            f"NaN or inf end-effector position or gripper state at steps {bad_steps[:10].tolist()}"
        )
    for step in range(1 if np.ndim(episode.X_WC) == 2 else episode.steps):
        _check_rigid(episode.X_WC_at(step))
    intrinsics = episode.intrinsics()
    k = push_contact_step(episode, contact_step(gripper, settings.close_threshold), settings)
    trajectory_steps = post_contact_steps(p_WE, gripper >= settings.close_threshold, k, settings)
    if len(trajectory_steps) < 2:
        raise SourceDataError(f"the end-effector does not move after the gripper closes at step {k}")
    frame, unobscured = first_unobscured_frame(episode, intrinsics, k, settings)
    X_WC = episode.X_WC_at(frame)
    uv = project_into_camera(intrinsics, X_WC, p_WE[trajectory_steps])
    contact = uv[0]
    if not np.all(np.isfinite(contact)):
        raise SourceDataError(f"the contact (step {k}) is behind camera frame {frame}; check X_WC")
    # Points behind the camera (NaN) count as outside the image: the trajectory is cut there too.
    waypoints = waypoints_until_image_exit(uv, intrinsics.width, intrinsics.height)
    if len(waypoints) == 0:
        raise SourceDataError(
            f"the contact (step {k}) projects to ({contact[0]:.1f}, {contact[1]:.1f}), outside the "
            f"{intrinsics.width}x{intrinsics.height} image; check K and X_WC"
        )
    if len(waypoints) < 2:
        raise SourceDataError(
            f"the post-contact trajectory leaves the image right after the contact (step {k})"
        )
    task = task or episode.task or str(episode.instruction)
    return ExtractedRecord(
        task=task,
        object_name=object_name or episode.object_name or object_name_from_task(task),
        source="robot",
        waypoints=waypoints,
        image=np.asarray(episode.rgb[frame]),
        mask=episode.object_mask_at(frame),
        camera=CameraInfo(intrinsics=intrinsics, X_WC=X_WC),
        provenance={
            "episode": episode_name,
            "instruction": str(episode.instruction),
            "image_frame": frame,
            "object_unobscured": unobscured,
            "contact_step": k,
            "trajectory_steps": trajectory_steps[: len(waypoints)],
        },
    )
