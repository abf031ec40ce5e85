"""Push plans: where the hand's closed fingertips press on a surface to close a door or a drawer.

A push affordance (contact "push") is a point p_WC on the surface and the direction to push it.
The hand points along the push (z_G = direction, or tilted down from it): its fingertips stop
`standoff` short of p_WC at the end of the approach, the fingers close there, and the post-contact
motion presses on (the sequencer bounds the force). The standoff covers an estimated contact that
lies on the far side of a thin part (a door seen from behind its outer face). A level hand with a
vertical closing axis y_G is tried first: the hand body is narrow across y_G (60 mm), so the door
can turn a long way under the fingertips before it meets the hand. Low pushes far to the side are
out of the Panda's reach with a level hand; tilted down by 30-45 deg (closing axis level, so the
hand body stays behind the fingertips' plane) they are within it.

A pose is rejected when cloud points lie in the hand's path: the box of the hand body and the open
fingers swept from the pre-push pose to the push pose. The first orientation whose pre-push and
push poses both have IK solutions, with room to push on (grasp_planner.path_room: every joint
`min_path_room` of its range from its limits along the first `path_distances` of the push), wins,
else the reachable one with the most room; IK starts from the home posture (an elbow-up arm clear
of the table), not from wherever the arm waits, and the push pose's from the pre-push one. Told
where the arm waits, a pose is taken only with a clear way there (straight, or through a via
posture: control/clearance.py), unless no pose has one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ram_drake import panda
from ram_drake.control.clearance import ClearanceConfig, clear_way, way_points
from ram_drake.control.grasp import FINGERTIP_Z, HAND_BODY_SIZE, HAND_FRONT_Z
from ram_drake.control.grasp_planner import path_room
from ram_drake.control.ik import IKError, IKSettings, solve_tcp_ik
from ram_drake.messages import GraspPlan, WorldAffordance
from ram_drake.panda import HAND_OPENING_MAX

if TYPE_CHECKING:  # the planners take a plant for IK (control/ik.py); they import no Drake
    from pydrake.multibody.plant import MultibodyPlant


class PushPlanningError(RuntimeError):
    """No reachable, unobstructed hand pose pushes the contact along the direction (says why)."""


@dataclass(frozen=True)
class PushPlannerConfig:
    standoff: float = 0.04  # m: the fingertips stop this far short of the contact point
    pregrasp_distance: float = 0.10  # m further back along the push: where the approach starts
    # (pitch, roll) in degrees, tried in order: the hand level with the closing axis vertical, then
    # horizontal, then tilted down (reaching low, far-sideways pushes) with the closing axis level,
    # so the hand body stays behind the fingertips.
    orientations: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (0.0, 180.0),
        (0.0, 90.0),
        (0.0, 270.0),
        (30.0, 90.0),
        (30.0, 270.0),
        (45.0, 90.0),
        (45.0, 270.0),
    )
    max_collision_points: int = 5  # cloud points allowed in the hand's path (noise allowance)
    # A contact too low to push (the hand would meet the table: a transferred contact on a drawer
    # front's bottom edge) moves up the surface in these steps, as far as max_raise, to points with
    # at least surface_points cloud points within surface_radius (the part is there).
    raise_step: float = 0.02  # m
    max_raise: float = 0.08  # m
    surface_radius: float = 0.015  # m
    surface_points: int = 5
    # m along the push where the arm is solved too, and the room (fraction of each joint's range)
    # that takes a pose at once (grasp_planner.path_room): a drawer pushed with joint 5 at its limit
    # slid sideways off its front (memory drawers 0 and 4 at 0.09 m open).
    path_distances: tuple[float, ...] = (0.1, 0.2)
    min_path_room: float = 0.05
    ik: IKSettings = IKSettings()
    way: ClearanceConfig = ClearanceConfig()  # the way from q_current to the pre-push


def hand_pose(
    p_WC: np.ndarray, direction_W: np.ndarray, roll: float, standoff: float, pitch: float = 0.0
) -> np.ndarray:
    """X_WG pushing p_WC along direction_W: the fingertips `standoff` short of p_WC along it, the
    approach axis z_G along it tilted down by `pitch` (rad), the closing axis y_G turned by `roll`
    (rad) about z_G from the vertical (from world x when the push is vertical)."""
    d = np.asarray(direction_W, dtype=float) / np.linalg.norm(direction_W)
    reference = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    up = reference - (reference @ d) * d
    up /= np.linalg.norm(up)
    z = np.cos(pitch) * d - np.sin(pitch) * up
    y0 = np.sin(pitch) * d + np.cos(pitch) * up
    x0 = np.cross(y0, z)
    y = np.cos(roll) * y0 - np.sin(roll) * x0
    X_WG = np.eye(4)
    X_WG[:3, 0] = np.cross(y, z)
    X_WG[:3, 1] = y
    X_WG[:3, 2] = z
    X_WG[:3, 3] = np.asarray(p_WC, dtype=float) - standoff * d - FINGERTIP_Z * z
    return X_WG


def points_in_path(cloud_W: np.ndarray, X_WG: np.ndarray, travel: float) -> int:
    """How many cloud points lie in the box of the hand body and open fingers at X_WG, swept back
    `travel` (m) against its approach axis (the path from the pre-push pose)."""
    p_G = (np.asarray(cloud_W, dtype=float) - X_WG[:3, 3]) @ X_WG[:3, :3]
    half_x = HAND_BODY_SIZE[0] / 2
    half_y = max(HAND_BODY_SIZE[1], HAND_OPENING_MAX) / 2
    z_back = HAND_FRONT_Z - HAND_BODY_SIZE[2] - travel
    inside = (np.abs(p_G[:, 0]) <= half_x) & (np.abs(p_G[:, 1]) <= half_y)
    inside &= (p_G[:, 2] >= z_back) & (p_G[:, 2] <= FINGERTIP_Z)
    return int(np.count_nonzero(inside))


def plan_push(
    plant: MultibodyPlant,
    cloud_W: np.ndarray,
    affordance: WorldAffordance,
    config: PushPlannerConfig | None = None,
    q_current: np.ndarray | None = None,
) -> GraspPlan:
    """A reachable push plan (GraspPlan with contact "push") for a push affordance; cloud_W (N, 3)
    is the scene near the contact, for the path check. q_current: where the arm waits; given, the
    way from it to the pre-push must keep the arm and hand clear of the scene (clearance.clear_way;
    a pose without one is taken only when no pose has one)."""
    config = config or PushPlannerConfig()
    if affordance.contact != "push":
        raise PushPlanningError(f"plan_push needs a push affordance, got contact {affordance.contact!r}")
    failures: list[str] = []
    blocked = tried = 0
    best: tuple[float, GraspPlan] | None = None
    unclear: GraspPlan | None = None  # the first reachable plan without a clear way to it
    scene = way_points(cloud_W, config.way)
    points = push_points(cloud_W, affordance.p_WC, config)
    for p_WC in points:
        for pitch, roll in config.orientations:
            tried += 1
            X_WG = hand_pose(
                p_WC, affordance.direction_W, np.radians(roll), config.standoff, np.radians(pitch)
            )
            if points_in_path(cloud_W, X_WG, config.pregrasp_distance) > config.max_collision_points:
                blocked += 1
                continue
            X_WG_pre = X_WG.copy()
            X_WG_pre[:3, 3] -= config.pregrasp_distance * X_WG[:3, 2]
            try:
                q_pre = solve_tcp_ik(plant, X_WG_pre, panda.Q_HOME, settings=config.ik)
                q_push = solve_tcp_ik(plant, X_WG, q_pre, settings=config.ik)
            except IKError as error:
                failures.append(f"pitch {pitch:.0f} deg, roll {roll:.0f} deg: {error}")
                continue
            plan = GraspPlan(X_WG_pre, X_WG, q_pre, q_push, 0.0, None, tried, contact="push")
            if q_current is not None:
                clear, q_via = clear_way(plant, scene, q_current, q_pre, X_WG_pre, config.way)
                if not clear:
                    failures.append(f"pitch {pitch:.0f} deg, roll {roll:.0f} deg: no clear way to it")
                    unclear = unclear or plan
                    continue
                plan = replace(plan, q_via=q_via)
            room = path_room(plant, X_WG, q_push, affordance.direction_W, config.path_distances, config.ik)
            if best is None or room > best[0]:
                best = (room, plan)
            if room >= config.min_path_room:
                return best[1]
    if best is not None or unclear is not None:
        return replace(best[1] if best is not None else unclear, candidates_tried=tried)
    raise PushPlanningError(
        f"no push of {np.round(affordance.p_WC, 3).tolist()} along "
        f"{np.round(affordance.direction_W, 3).tolist()} (from {len(points)} points up the surface): "
        f"{blocked} of {tried} hand poses are blocked by the scene, the rest unreachable; first failure: "
        f"{failures[0] if failures else 'none'}"
    )


def push_points(cloud_W: np.ndarray, p_WC: np.ndarray, config: PushPlannerConfig) -> list[np.ndarray]:
    """The contact, then points above it (config.raise_step apart, up to config.max_raise) that lie
    on the scene's surface: at least config.surface_points cloud points within config.surface_radius."""
    p_WC = np.asarray(p_WC, dtype=float)
    points = [p_WC]
    cloud_W = np.asarray(cloud_W, dtype=float).reshape(-1, 3)
    for k in range(1, int(round(config.max_raise / config.raise_step)) + 1):
        p = p_WC + np.array([0.0, 0.0, k * config.raise_step])
        near = np.count_nonzero(np.linalg.norm(cloud_W - p, axis=1) <= config.surface_radius)
        if near >= config.surface_points:
            points.append(p)
    return points
