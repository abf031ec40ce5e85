"""The handle mask from its box, with occlusion from depth, and the distance-to-mask metric."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ram_drake.geometry import CameraIntrinsics, GeometryError
from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world, load_scenario
from ram_drake.station.station import MakeStation
from ram_drake.tasks.part_mask import PartNotVisibleError, distance_to_mask, part_depth, part_mask
from ram_drake.tasks.registry import get_task

CAMERA = CameraIntrinsics(200, 200, 100.0, 100.0, 99.5, 99.5)
X_WC = np.eye(4)  # the camera at the origin, looking along +z


def box_at(x, y, z, rpy=(0.0, 0.0, 0.0)):
    return RigidTransform(RollPitchYaw(*rpy), [x, y, z]).GetAsMatrix4()


def test_a_cube_ahead_masks_its_front_face():
    mask = part_mask(box_at(0, 0, 2.0), (0.2, 0.2, 0.2), CAMERA, X_WC)
    rows, cols = np.nonzero(mask)
    half = 100.0 * 0.1 / 1.9  # the front face, 1.9 m away, spans +-5.26 px
    assert cols.min() == pytest.approx(99.5 - half, abs=1) and cols.max() == pytest.approx(99.5 + half, abs=1)
    assert rows.min() == pytest.approx(99.5 - half, abs=1) and rows.max() == pytest.approx(99.5 + half, abs=1)
    assert mask.sum() == pytest.approx((2 * half) ** 2, rel=0.25)


def test_the_mask_moves_and_turns_with_the_box():
    bar = (0.3, 0.02, 0.02)  # long along its x
    lying = part_mask(box_at(0.5, 0, 2.0), bar, CAMERA, X_WC)
    standing = part_mask(box_at(0.5, 0, 2.0, rpy=(0, 0, np.pi / 2)), bar, CAMERA, X_WC)
    for mask in (lying, standing):
        assert np.nonzero(mask)[1].mean() == pytest.approx(99.5 + 100 * 0.5 / 2.0, abs=1.5)
    rows, cols = np.nonzero(lying)
    assert np.ptp(cols) > 5 * np.ptp(rows)
    rows, cols = np.nonzero(standing)
    assert np.ptp(rows) > 5 * np.ptp(cols)


def test_nearer_depth_occludes_and_invalid_depth_does_not():
    pose, size = box_at(0, 0, 2.0), (0.2, 0.2, 0.2)
    full = part_mask(pose, size, CAMERA, X_WC)
    far = np.full((200, 200), 5.0, dtype=np.float32)
    assert np.array_equal(part_mask(pose, size, CAMERA, X_WC, far), full)
    surface = np.full((200, 200), 1.9, dtype=np.float32)  # exactly the box's front face
    assert np.array_equal(part_mask(pose, size, CAMERA, X_WC, surface), full)
    half_covered = far.copy()
    half_covered[:, :100] = 1.0  # something 1 m away covers the left half of the image
    half_covered[:, 150:] = np.nan  # invalid depth never occludes
    mask = part_mask(pose, size, CAMERA, X_WC, half_covered)
    assert not mask[:, :100].any() and np.array_equal(mask[:, 100:], full[:, 100:])


def test_boxes_behind_or_beside_the_camera_have_empty_masks():
    assert not part_mask(box_at(0, 0, -2.0), (0.2, 0.2, 0.2), CAMERA, X_WC).any()
    assert not part_mask(box_at(5.0, 0, 1.0), (0.2, 0.2, 0.2), CAMERA, X_WC).any()
    with pytest.raises(PartNotVisibleError, match="out of view"):
        distance_to_mask((10, 10), np.zeros((5, 5), dtype=bool))


def test_distance_to_mask_known_answers():
    mask = np.zeros((50, 60), dtype=bool)
    mask[20:25, 30:35] = True  # rows 20..24, columns 30..34
    assert distance_to_mask((32, 22), mask) == 0.0
    assert distance_to_mask((44, 22), mask) == pytest.approx(10.0)
    assert distance_to_mask((37, 28), mask) == pytest.approx(5.0)  # (3, 4) from the corner (34, 24)


def test_bad_inputs_are_geometry_errors():
    with pytest.raises(GeometryError, match="positive"):
        part_mask(box_at(0, 0, 2), (0.2, 0.0, 0.2), CAMERA, X_WC)
    with pytest.raises(GeometryError, match="depth is"):
        part_mask(box_at(0, 0, 2), (0.2, 0.2, 0.2), CAMERA, X_WC, np.ones((10, 10)))
    with pytest.raises(GeometryError, match="4x4"):
        part_mask(np.eye(3), (0.2, 0.2, 0.2), CAMERA, X_WC)


@pytest.mark.parametrize("name", ["open the drawer", "open the microwave", "pickup the mug"])
def test_the_computed_handle_mask_lies_on_the_rendered_handle(name, tmp_path):
    episode = get_task(name).make_episode(1, cache_dir=tmp_path)
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default")
    scenario.directives = scenario.directives + episode.directives
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    episode.set_initial_state(plant, plant_context)
    config = scenario.cameras["camera0"]
    depth = station.GetOutputPort("camera0.depth_image").Eval(context).data[:, :, 0]
    label = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    X_WP = episode.handle_pose(plant, plant_context)
    mask = part_mask(
        X_WP, episode.target.handle.size, camera_intrinsics(config), camera_pose_in_world(config), depth
    )
    assert mask.sum() > 20
    handle_body = plant.GetBodyByName(
        episode.target.handle.body, plant.GetModelInstanceByName(name.split()[-1])
    )
    assert (label[mask] == int(handle_body.index())).mean() > 0.9  # the handle's own body
    entry = part_depth(
        X_WP, episode.target.handle.size, camera_intrinsics(config), camera_pose_in_world(config)
    )
    # and the rendered surface is the box's, not the door or wall behind it
    assert np.median(np.abs(depth[mask] - entry[mask])) < 0.005
    u, v = np.argwhere(mask).mean(axis=0)[::-1]
    assert distance_to_mask((u, v + 40), mask) > 5  # 40 px below the handle is off it


def test_part_depth_is_the_distance_to_the_front_face():
    entry = part_depth(box_at(0, 0, 2.0), (0.2, 0.2, 0.2), CAMERA, X_WC)
    assert entry[100, 100] == pytest.approx(1.9)
    assert np.isinf(entry[0, 0])
