"""From a 3D affordance to joint goals: antipodal grasps near the contact, then IK, falling through.

RAM's execution step (paper section 3.4, authors' code): among dense grasp proposals on the cropped
cloud, take the one closest to c3D (preferably within 0.05 m, else the closest anywhere), grasp, then
move along tau3D. Here proposals come from ram_drake.control.grasp in shells widening around the
contact, are ranked by distance to it, and the first whose pre-grasp and grasp poses both have IK
solutions within the joint limits, with room to move along tau3D, wins: a contact that lands a few
cm off a handle still grasps it.

Room to move: a hand pose may be reachable only with a joint at the edge of its range (low handles
pulled with a level hand put joint 5 within 0.02 rad of its limit), and the post-contact motion then
stalls there. So the arm is also solved along the first `path_distances` of the motion (IK chained
from the grasp's), and a plan is taken at once only when every joint keeps `min_path_room` of its
range along it; otherwise the candidates go on being tried, and when none has that room the first
reachable one is taken (a grasp from an approach far off the preferred one holds a handle badly).

The arm itself: the sampler keeps the hand out of the cloud, and the planner keeps the arm's links
(their collision capsules, panda.arm_capsules) out of it at the pre-grasp, the grasp and halfway
between, and the arm and hand on their way from where the arm waits to the pre-grasp (straight, or
through a via posture: control/clearance.py). A shell whose reachable grasps all bring the arm into
the cloud does not end the search: the next shells up to fallback_search_distance are tried for a
clear grasp first.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from ram_drake import panda
from ram_drake.control.clearance import ClearanceConfig, arm_meets, clear_way, way_points
from ram_drake.control.grasp import (
    HAND_REACH,
    GraspCandidate,
    GraspCloud,
    GraspError,
    GraspSamplerConfig,
    sample_grasp_cloud,
)
from ram_drake.control.ik import IKError, IKSettings, solve_tcp_ik
from ram_drake.messages import GraspPlan, WorldAffordance

if TYPE_CHECKING:  # the planners take a plant for IK (control/ik.py); they import no Drake
    from pydrake.multibody.plant import MultibodyPlant


class GraspPlanningError(RuntimeError):
    """No grasp near the contact could be sampled, or none of them is reachable (says why)."""


@dataclass(frozen=True)
class GraspPlannerConfig:
    pregrasp_distance: float = 0.10  # m, back along the approach axis from the grasp
    # A contact that misses the graspable part still gets executed, as in the paper (section 3.4):
    # grasps are sought within the sampler's contact_radius of c3D first, then in shells that widen by
    # contact_radius up to this distance, and the closest reachable one is taken.
    max_contact_distance: float = 0.15  # m
    # Candidates approaching within this angle of the preferred approach go first (closest to the
    # contact among them); the rest follow, so an awkward grasp is tried only when no aligned one works.
    max_approach_angle: float = np.deg2rad(35.0)  # rad
    # The arm's links (panda.arm_capsules) at the pre-grasp, the grasp and halfway between must keep
    # this clearance from the cloud (the hand itself is checked by the sampler): a grasp on a bowl's
    # rim beside a tall bottle brought the elbow down onto the bottle's cap.
    arm_clearance: float = 0.005  # m
    # A shell whose reachable grasps all bring the arm into the cloud does not end the search at
    # once: the next shells, up to this distance from the contact, are searched for a clear one, and
    # the nearer grasp is taken only when they have none (a bowl's rim beside a bottle: the rim
    # 5-10 cm round was free). Only the arm: a grasp far off the preferred approach near the contact
    # held a microwave's handle where an aligned one 7 cm along it slipped off.
    fallback_search_distance: float = 0.10  # m
    max_candidates: int = 20  # IK is tried on at most this many of a shell's best-ranked candidates
    # A candidate whose approach is within this angle of one that just failed IK, at a TCP this close,
    # is skipped, so the attempts spread over different approaches.
    similar_approach_angle: float = np.deg2rad(10.0)  # rad
    similar_distance: float = 0.01  # m
    # m along the affordance's direction from the grasp where the arm is solved too (see above), and
    # the room to each joint limit (a fraction of its range, joint_limit_room) that takes a plan at once.
    path_distances: tuple[float, ...] = (0.1, 0.2)
    min_path_room: float = 0.05
    # The hand is checked against the cloud swept back over the whole approach from the pre-grasp
    # (pregrasp_distance; the sampler's default 5 cm let a hand coming in at 60 deg meet a mug).
    sampler: GraspSamplerConfig = GraspSamplerConfig(approach_distance=0.10)
    ik: IKSettings = IKSettings()
    way: ClearanceConfig = ClearanceConfig()  # the way from q_current to the pre-grasp


def plan_grasp(
    plant: MultibodyPlant,
    cloud_W: np.ndarray,
    affordance: WorldAffordance,
    q_current: np.ndarray,
    viewpoint_W: np.ndarray,
    rng: np.random.Generator,
    config: GraspPlannerConfig | None = None,
    preferred_approach_W: np.ndarray | None = None,
) -> GraspPlan:
    """The reachable grasp closest to affordance.p_WC on cloud_W (N, 3, world frame).

    Grasps are sampled in shells about the contact (within the sampler's contact_radius, then wider
    by as much each time, up to config.max_contact_distance); the first shell with a reachable grasp
    gives the plan. viewpoint_W: the camera position (orients the estimated normals).
    preferred_approach_W: the approach to favour (default: default_approach, against a pull, along a
    push); within a shell, candidates within config.max_approach_angle of it are tried first, each
    group closest-to-contact first.
    """
    config = config or GraspPlannerConfig()
    if preferred_approach_W is None:
        preferred_approach_W = default_approach(affordance, viewpoint_W)
    step = config.sampler.contact_radius
    try:
        cloud = GraspCloud(
            cloud_W,
            viewpoint_W=viewpoint_W,
            config=config.sampler,
            p_WC=affordance.p_WC,
            radius=max(config.max_contact_distance, step) + HAND_REACH,
        )
    except GraspError as error:
        raise GraspPlanningError(f"no grasp candidate near the contact: {error}") from None
    sampled: list[str] = []
    unreachable: list[str] = []
    tried = 0
    fallback: GraspPlan | None = None  # the nearest reachable plan whose arm meets the cloud
    obstacles = cKDTree(cloud.collision_points)  # the arm's postures are checked on these
    scene = way_points(cloud.collision_points, config.way)  # the ways to the pre-grasp on these
    inner = 0.0
    while inner < max(config.max_contact_distance, step) - 1e-9:
        outer = min(inner + step, max(config.max_contact_distance, step))
        try:
            candidates = sample_grasp_cloud(
                cloud, rng, affordance.p_WC, preferred_approach_W, shell=(inner, outer)
            )
        except GraspError as error:
            sampled.append(f"within {inner:.2f}-{outer:.2f} m: {error}")
            candidates = []
        if candidates:
            plan, clear, shell_tried, failures = _first_reachable(
                plant,
                candidates,
                q_current,
                preferred_approach_W,
                affordance.direction_W,
                obstacles,
                scene,
                config,
            )
            tried += shell_tried
            if plan is not None:
                if clear:
                    return replace(plan, candidates_tried=tried)
                fallback = fallback or plan  # taken if no clear one turns up
            else:
                unreachable.append(
                    f"none of the {shell_tried} grasps tried within {inner:.2f}-{outer:.2f} m (of "
                    f"{len(candidates)} candidates, varied in approach) is reachable; first failure: "
                    f"{(failures or ['none'])[0]}"
                )
        if fallback is not None and outer >= config.fallback_search_distance - 1e-9:
            break
        inner = outer
    if fallback is not None:
        return replace(fallback, candidates_tried=tried)
    where = f"within {config.max_contact_distance:.2f} m of {np.round(affordance.p_WC, 3).tolist()}"
    if not unreachable:
        raise GraspPlanningError(f"no grasp candidate {where}: " + "; ".join(sampled))
    raise GraspPlanningError(f"no reachable grasp {where}: " + "; ".join(unreachable))


def _first_reachable(
    plant: MultibodyPlant,
    candidates: list[GraspCandidate],
    q_current: np.ndarray,
    preferred_approach_W: np.ndarray,
    direction_W: np.ndarray,
    obstacles: cKDTree,
    scene: cKDTree,
    config: GraspPlannerConfig,
) -> tuple[GraspPlan | None, bool, int, list[str]]:
    """The first candidate with IK solutions for pre-grasp and grasp that keep the arm clear of the
    cloud and config.min_path_room along direction_W, aligned approaches first (at most
    config.max_candidates tried, spread over approaches); else the first reachable clear one; else
    the first reachable one. (plan or None, arm clear, tried, failures)."""
    preferred = np.asarray(preferred_approach_W, dtype=float) / np.linalg.norm(preferred_approach_W)
    aligned = [c for c in candidates if c.X_WG[:3, 2] @ preferred >= np.cos(config.max_approach_angle)]
    candidates = aligned + [
        c for c in candidates if c.X_WG[:3, 2] @ preferred < np.cos(config.max_approach_angle)
    ]
    failures: list[str] = []
    failed_poses: list[np.ndarray] = []
    best: tuple[float, GraspPlan] | None = None
    first: GraspPlan | None = None
    blocked: GraspPlan | None = None  # the first reachable plan whose arm meets the cloud
    tried = 0
    for k, candidate in enumerate(candidates):
        if tried == config.max_candidates:
            break
        if any(_similar(candidate.X_WG, X, config) for X in failed_poses):
            continue  # IK just failed (or left no room) on nearly this pose: try a different approach
        tried += 1
        failed_poses.append(candidate.X_WG)
        # Both twins of the symmetric hand, IK near the home posture; the one with the most room to
        # each joint limit along the motion wins (a wrist at its limit cannot follow a door's arc).
        twins: list[tuple[float, GraspPlan]] = []
        for X_WG in _symmetric_variants(candidate.X_WG):
            X_WG_pregrasp = X_WG.copy()
            X_WG_pregrasp[:3, 3] -= config.pregrasp_distance * X_WG[:3, 2]
            try:
                q_pregrasp = solve_tcp_ik(plant, X_WG_pregrasp, q_current, panda.Q_HOME, config.ik)
                q_grasp = solve_tcp_ik(plant, X_WG, q_pregrasp, settings=config.ik)
            except IKError as error:
                failures.append(f"candidate {k}: {error}")
                continue
            plan = GraspPlan(X_WG_pregrasp, X_WG, q_pregrasp, q_grasp, candidate.width, candidate, tried)
            postures = (q_pregrasp, 0.5 * (q_pregrasp + q_grasp), q_grasp)
            if any(arm_meets(obstacles, q, config.arm_clearance) for q in postures):
                failures.append(f"candidate {k}: the arm would meet the cloud")
                blocked = blocked or plan
                continue
            room = path_room(plant, X_WG, q_grasp, direction_W, config.path_distances, config.ik)
            twins.append((room, plan))
        roomier = None  # the roomier twin with a clear way to its pre-grasp
        for room, plan in sorted(twins, key=lambda twin: -twin[0]):
            if best is not None and room <= best[0]:
                break  # it could not be the plan: not the first, no roomier than the best (no way checked)
            clear, q_via = clear_way(plant, scene, q_current, plan.q_pregrasp, plan.X_WG_pregrasp, config.way)
            if clear:
                roomier = (room, replace(plan, q_via=q_via))
                break
            failures.append(f"candidate {k}: no way to its pre-grasp keeps the arm clear of the cloud")
            blocked = blocked or plan
        if roomier is None:
            continue
        if first is None:
            first = roomier[1]
        if best is None or roomier[0] > best[0]:
            best = roomier
        if best[0] >= config.min_path_room:
            break
    if best is None:
        return (None if blocked is None else replace(blocked, candidates_tried=tried)), False, tried, failures
    # Without a roomy grasp the first reachable one (the most aligned and closest) is held: a handle
    # grasped from an approach far from the preferred one slips (a drawer lost at once, its hand
    # tilted 45 deg for 0.047 of room where the level grasp had none and opened it).
    plan = best[1] if best[0] >= config.min_path_room else first
    return replace(plan, candidates_tried=tried), True, tried, []


def path_room(
    plant: MultibodyPlant,
    X_WG: np.ndarray,
    q: np.ndarray,
    direction_W: np.ndarray,
    distances: tuple[float, ...],
    ik: IKSettings,
) -> float:
    """The least joint_limit_room of the arm at q (which puts the TCP at X_WG) and along the straight
    motion by `distances` (m) along direction_W, each posture solved from the one before; 0 where
    the motion leaves the arm's reach within the limits' margins."""
    room = joint_limit_room(q)
    step = np.asarray(direction_W, dtype=float) / np.linalg.norm(direction_W)
    for distance in distances:
        X_WG_along = X_WG.copy()
        X_WG_along[:3, 3] += distance * step
        try:
            q = solve_tcp_ik(plant, X_WG_along, q, settings=replace(ik, restarts=0))
        except IKError:
            return 0.0
        room = min(room, joint_limit_room(q))
    return room


def default_approach(affordance: WorldAffordance, viewpoint_W: np.ndarray) -> np.ndarray:
    """Approach against a pull (a direction coming towards the camera), along a push (going away).

    A drawer pulled open or a mug lifted towards an overhead camera is approached against the
    motion; a drawer pushed shut, along it.
    """
    towards_camera = affordance.direction_W @ (np.asarray(viewpoint_W, dtype=float) - affordance.p_WC) >= 0
    return -affordance.direction_W if towards_camera else affordance.direction_W


def _similar(X_a: np.ndarray, X_b: np.ndarray, config: GraspPlannerConfig) -> bool:
    return bool(
        np.linalg.norm(X_a[:3, 3] - X_b[:3, 3]) <= config.similar_distance
        and X_a[:3, 2] @ X_b[:3, 2] >= np.cos(config.similar_approach_angle)
    )


def joint_limit_room(q: np.ndarray) -> float:
    """The smallest distance of any joint to its nearer limit, as a fraction of that joint's range."""
    q = np.asarray(q, dtype=float)
    return float(np.min(np.minimum(q - panda.Q_MIN, panda.Q_MAX - q) / (panda.Q_MAX - panda.Q_MIN)))


def _symmetric_variants(X_WG: np.ndarray) -> list[np.ndarray]:
    """The grasp and its twin turned 180 degrees about the approach axis (the hand is symmetric)."""
    turned = X_WG.copy()
    turned[:3, 0] *= -1
    turned[:3, 1] *= -1
    return [X_WG, turned]
