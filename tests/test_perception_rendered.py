"""Lifting on rendered task scenes: the support's normal lets a lift be lifted to "up"."""

from functools import lru_cache

import numpy as np
import pytest

from ram_drake.evaluation.diagnostics import angle_deg, image_direction
from ram_drake.evaluation.perception_harness import render_scene
from ram_drake.geometry import invert_pose, object_crop, project_points, transform_points
from ram_drake.perception.lifting import LiftingConfig, lift_affordance
from ram_drake.perception.transfer import Affordance2D

pytestmark = pytest.mark.slow


@lru_cache(maxsize=4)
def scene_of(task: str, seed: int):
    return render_scene(task, seed, "memory")


def lifted_error_deg(task: str, seed: int, config: LiftingConfig, known_up: bool) -> float:
    """The angle (deg) between up and the lifting of a perfect 2D lift at the grip, in the
    object-centric crop of the rendered scene (up from the camera's pose, or from depth)."""
    scene = scene_of(task, seed)
    truth = scene.truth
    crop = object_crop(scene.mask, 0.5, 384)
    intrinsics = crop.intrinsics(truth.intrinsics)
    depth, mask = crop.apply(truth.depth, nearest=True), crop.apply(scene.mask, nearest=True)
    p_W = truth.parts[0].X_WP[:3, 3]  # the grip's centre
    (uv,) = project_points(intrinsics, transform_points(invert_pose(truth.X_WC), p_W)[None])
    rows, cols = np.nonzero(mask)
    nearest = np.argmin((cols - uv[0]) ** 2 + (rows - uv[1]) ** 2)
    contact = np.array([cols[nearest], rows[nearest]], dtype=float)
    up_uv = image_direction(intrinsics, truth.X_WC, p_W, np.array([0.0, 0.0, 1.0]))
    lift = Affordance2D(
        contact, up_uv, np.stack([contact, contact + 10 * up_uv]), np.ones(2), np.ones(2, bool), 2, 1.0
    )
    up_C = truth.X_WC[:3, :3].T @ np.array([0.0, 0.0, 1.0]) if known_up else None
    lifted = lift_affordance(lift, depth, intrinsics, 0, config, mask, up_C)
    return angle_deg(truth.X_WC[:3, :3] @ lifted.direction_C, [0.0, 0.0, 1.0])


@pytest.mark.parametrize("known_up", [True, False])
def test_a_lifted_mug_and_bottle_neck_lift_to_up_with_the_support_normal(known_up):
    config = LiftingConfig()  # the support's normal is a candidate by default
    assert lifted_error_deg("pickup the mug", 5, config, known_up) < 5.0
    assert lifted_error_deg("pickup the bottle", 6, config, known_up) < 5.0


def test_without_the_support_normal_a_bottle_neck_has_no_up_candidate():
    # The crop around the neck holds the neck's own normals only, all horizontal (measured 90 deg).
    paper = LiftingConfig(support_normal=False, max_descent_deg=90.0, up_margin_deg=0.0)
    assert lifted_error_deg("pickup the bottle", 6, paper, True) > 45.0
