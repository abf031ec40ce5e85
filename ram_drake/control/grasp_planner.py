"""From a 3D affordance to joint goals: antipodal grasps near the contact, then IK, falling through.

RAM's execution step (paper section 3.4, authors' code): among dense grasp proposals on the cropped
cloud, take the one closest to c3D (within 0.05 m), grasp, then move along tau3D. Here proposals
come from ram_drake.control.grasp, are ranked by distance to the contact, and the first whose
pre-grasp and grasp poses both have IK solutions within the joint limits wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from ram_drake.control.grasp import GraspError, GraspSamplerConfig, sample_grasps
from ram_drake.control.ik import IKError, IKSettings, solve_tcp_ik
from ram_drake.messages import GraspPlan, WorldAffordance


class GraspPlanningError(RuntimeError):
    """No grasp near the contact could be sampled, or none of them is reachable (says why)."""


@dataclass(frozen=True)
class GraspPlannerConfig:
    pregrasp_distance: float = 0.10  # m, back along the approach axis from the grasp
    # Candidates approaching within this angle of the preferred approach go first (closest to the
    # contact among them); the rest follow, so an awkward grasp is tried only when no aligned one works.
    max_approach_angle: float = np.deg2rad(35.0)  # rad
    max_candidates: int = 20  # IK is tried on at most this many of the best-ranked candidates
    # A candidate whose approach is within this angle of one that just failed IK, at a TCP this close,
    # is skipped, so the attempts spread over different approaches.
    similar_approach_angle: float = np.deg2rad(10.0)  # rad
    similar_distance: float = 0.01  # m
    sampler: GraspSamplerConfig = GraspSamplerConfig()
    ik: IKSettings = IKSettings()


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
    """The best reachable grasp near affordance.p_WC on cloud_W (N, 3, world frame).

    viewpoint_W: the camera position (orients the estimated normals). preferred_approach_W: the
    approach to favour (default: default_approach, against a pull, along a push); candidates
    within config.max_approach_angle of it are tried first, each group closest-to-contact first.
    """
    config = config or GraspPlannerConfig()
    if preferred_approach_W is None:
        preferred_approach_W = default_approach(affordance, viewpoint_W)
    try:
        candidates = sample_grasps(
            cloud_W,
            rng,
            viewpoint_W=viewpoint_W,
            p_WC=affordance.p_WC,
            preferred_approach_W=preferred_approach_W,
            config=config.sampler,
        )
    except GraspError as error:
        raise GraspPlanningError(f"no grasp candidate near the contact: {error}") from None
    preferred = np.asarray(preferred_approach_W, dtype=float) / np.linalg.norm(preferred_approach_W)
    aligned = [c for c in candidates if c.X_WG[:3, 2] @ preferred >= np.cos(config.max_approach_angle)]
    candidates = aligned + [
        c for c in candidates if c.X_WG[:3, 2] @ preferred < np.cos(config.max_approach_angle)
    ]
    failures: list[str] = []
    failed_poses: list[np.ndarray] = []
    tried = 0
    for k, candidate in enumerate(candidates):
        if tried == config.max_candidates:
            break
        if any(_similar(candidate.X_WG, X, config) for X in failed_poses):
            continue  # IK just failed on nearly this pose: try a different approach instead
        tried += 1
        failed_poses.append(candidate.X_WG)
        for X_WG in _symmetric_variants(candidate.X_WG):
            X_WG_pregrasp = X_WG.copy()
            X_WG_pregrasp[:3, 3] -= config.pregrasp_distance * X_WG[:3, 2]
            try:
                q_pregrasp = solve_tcp_ik(plant, X_WG_pregrasp, q_current, settings=config.ik)
                q_grasp = solve_tcp_ik(plant, X_WG, q_pregrasp, settings=config.ik)
            except IKError as error:
                failures.append(f"candidate {k}: {error}")
                continue
            return GraspPlan(X_WG_pregrasp, X_WG, q_pregrasp, q_grasp, candidate.width, candidate, tried)
    raise GraspPlanningError(
        f"none of the {tried} grasps tried (of {len(candidates)} candidates, varied in approach) near "
        f"{np.round(affordance.p_WC, 3).tolist()} "
        f"is reachable; first failure: {failures[0] if failures else 'none'}"
    )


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


def _symmetric_variants(X_WG: np.ndarray) -> list[np.ndarray]:
    """The grasp and its twin turned 180 degrees about the approach axis (the hand is symmetric)."""
    turned = X_WG.copy()
    turned[:3, 0] *= -1
    turned[:3, 1] *= -1
    return [X_WG, turned]
