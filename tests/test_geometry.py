"""The shared pinhole-camera floor: intrinsics validation, depth loading and shape errors."""

import numpy as np
import pytest

from ram_drake.geometry import (
    CameraIntrinsics,
    GeometryError,
    depth_to_point_cloud,
    estimate_normals,
    load_depth_image,
    voxel_downsample,
)


@pytest.mark.parametrize("name", ["fx", "fy", "cx", "cy"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_intrinsics_are_rejected(name, value):
    values = {"fx": 100.0, "fy": 100.0, "cx": 31.5, "cy": 23.5} | {name: value}
    with pytest.raises(GeometryError, match="intrinsics must be finite"):
        CameraIntrinsics(64, 48, **values)


def test_non_finite_intrinsic_matrix_is_rejected():
    K = CameraIntrinsics(64, 48, 100.0, 100.0, 31.5, 23.5).K
    K[1, 2] = np.nan
    with pytest.raises(GeometryError, match="intrinsics must be finite"):
        CameraIntrinsics.from_matrix(K, 64, 48)


def test_a_file_that_is_not_an_image_is_a_geometry_error(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a depth image")
    with pytest.raises(GeometryError, match="notes.txt is not an image file"):
        load_depth_image(str(notes))


def test_npy_depth_suffix_is_case_insensitive(tmp_path):
    depth = np.full((4, 5), 0.75, dtype=np.float32)
    with open(tmp_path / "depth.NPY", "wb") as file:
        np.save(file, depth)
    np.testing.assert_array_equal(load_depth_image(str(tmp_path / "depth.NPY")), depth)


@pytest.mark.parametrize("shape", [(48,), (2, 48, 64)])
def test_depth_of_the_wrong_dimension_is_a_geometry_error(shape):
    intrinsics = CameraIntrinsics(64, 48, 100.0, 100.0, 31.5, 23.5)
    with pytest.raises(
        GeometryError, match=r"depth image has shape \(.*\) but the intrinsics describe a 64x48"
    ):
        depth_to_point_cloud(intrinsics, np.ones(shape, np.float32))


def test_object_crop_keeps_the_camera_consistent():
    from ram_drake.geometry import object_crop, project_points

    intrinsics = CameraIntrinsics.from_fov(640, 480, 0.87)
    mask = np.zeros((480, 640), dtype=bool)
    mask[200:260, 300:380] = True
    crop = object_crop(mask, margin=0.5, long_side=384)
    assert max(crop.width, crop.height) == 384 and (crop.u0, crop.v0) == (260, 170)
    p_C = np.array([[0.05, 0.02, 1.1], [-0.03, 0.01, 0.9]])
    uv = project_points(intrinsics, p_C)
    # The crop's camera sees each point where the crop puts the full image's pixel.
    np.testing.assert_allclose(project_points(crop.intrinsics(intrinsics), p_C), crop.to_crop(uv), atol=1e-9)
    np.testing.assert_allclose(crop.from_crop(crop.to_crop(uv)), uv, atol=1e-9)
    cropped = crop.apply(mask, nearest=True)
    assert cropped.dtype == bool and cropped.shape == (crop.height, crop.width)
    assert cropped[tuple(np.round(crop.to_crop(np.array([340.0, 230.0]))).astype(int)[::-1])]


def test_object_crop_of_an_empty_mask_is_a_typed_error():
    from ram_drake.geometry import object_crop

    with pytest.raises(GeometryError, match="empty"):
        object_crop(np.zeros((10, 10), dtype=bool))


def test_estimated_normals_point_towards_the_viewpoint():
    grid = np.arange(-0.05, 0.05, 0.004)
    x, y = (g.ravel() for g in np.meshgrid(grid, grid))
    plane = np.stack([x, y, 0.01 * x], axis=1)  # slightly tilted about y
    expected = np.array([-0.01, 0.0, 1.0]) / np.linalg.norm([-0.01, 0.0, 1.0])
    np.testing.assert_allclose(
        estimate_normals(plane, [0.0, 0.0, 1.0], radius=0.015), np.tile(expected, (len(plane), 1)), atol=1e-6
    )
    np.testing.assert_allclose(
        estimate_normals(plane, [0.0, 0.0, -1.0], radius=0.015),
        -np.tile(expected, (len(plane), 1)),
        atol=1e-6,
    )


def test_the_voxel_grid_can_be_open3ds_and_averages_normals():
    import open3d as o3d

    rng = np.random.default_rng(0)
    cloud = rng.uniform([-0.3, 0.1, 0.4], [0.1, 0.3, 0.6], (5000, 3))
    points, _ = voxel_downsample(cloud, None, 0.01, corner="open3d")
    theirs = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud)).voxel_down_sample(0.01).points
    )
    assert len(points) == len(theirs) and np.allclose(np.sort(points, axis=0), np.sort(theirs, axis=0))
    # Two points in one voxel with opposite normals cancel: the voxel is dropped; aligned ones average.
    pair = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [0.1, 0.0, 0.0], [0.101, 0.0, 0.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.6, 0.8], [0.0, 0.8, 0.6]])
    points, averaged = voxel_downsample(pair, normals, 0.01)
    assert np.allclose(points, [[0.1005, 0.0, 0.0]]) and np.allclose(averaged, [[0.0, 1.0, 1.0] / np.sqrt(2)])
