"""A two-click demonstration of a chest of drawers, shared by the one-shot and Meshcat tests."""

import numpy as np

from ram_drake.geometry import invert_pose, object_crop, project_points, transform_points
from ram_drake.perception.pipeline import OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE

TASK = "open the drawer"
TARGET_SEED, DEMO_SEED = 0, 10  # memory split, both the chest of drawers of instance 0
PLANNED_BY_S = 2.6  # s: the grasp is planned once the perception posture is reached (2.3 s)


def drawer_demonstrations():
    """The demo scene's object-centric view (rgb, mask) and, per drawer joint, two clicks on it: the
    contact on the handle's centre and the end 15 cm along the pull (pixels (u, v) of the crop)."""
    from ram_drake.evaluation.perception_harness import render_scene

    scene = render_scene(TASK, DEMO_SEED, "memory")
    truth = scene.truth
    crop = object_crop(scene.mask, OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE)
    X_CW = invert_pose(truth.X_WC)
    clicks = {}
    for part in truth.parts:
        p_W = part.X_WP[:3, 3]
        clicks[part.name.split("::")[1]] = project_points(
            crop.intrinsics(truth.intrinsics),
            transform_points(X_CW, np.stack([p_W, p_W + 0.15 * part.motion_at(p_W)])),
        )
    assert set(clicks) == {"drawer0_slide", "drawer1_slide"}  # bottom and top
    return crop.apply(truth.rgb), crop.apply(scene.mask, nearest=True), clicks
