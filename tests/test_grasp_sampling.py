"""Antipodal grasp sampling: known answers on synthetic boxes, collision rejection, ranking, a real frame."""

import numpy as np
import pytest

from ram_drake.control.grasp import (
    GraspError,
    GraspSamplerConfig,
    sample_antipodal_grasps,
    sample_enclosing_grasps,
    sample_grasps,
)
from ram_drake.geometry import CameraIntrinsics, depth_to_point_cloud, load_depth_image
from ram_drake.panda import HAND_OPENING_MAX

X_AXIS, Y_AXIS, Z_AXIS = np.eye(3)


def box_surface(size, spacing=0.002, center=(0.0, 0.0, 0.0)):
    """Points on the six faces of an axis-aligned box (m) and their outward unit normals."""
    size = np.asarray(size, dtype=float)
    points, normals = [], []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        grids = [np.arange(-size[a] / 2, size[a] / 2 + 1e-9, spacing) for a in others]
        first, second = (g.ravel() for g in np.meshgrid(*grids, indexing="ij"))
        for sign in (-1.0, 1.0):
            face = np.zeros((len(first), 3))
            face[:, others[0]], face[:, others[1]], face[:, axis] = first, second, sign * size[axis] / 2
            normal = np.zeros_like(face)
            normal[:, axis] = sign
            points.append(face)
            normals.append(normal)
    return np.concatenate(points) + np.asarray(center), np.concatenate(normals)


def wall_behind_bar(y=0.045, half_size=0.15, spacing=0.003):
    """A plane at y (m) facing -y: the front of a cabinet behind a handle."""
    grid = np.arange(-half_size, half_size + 1e-9, spacing)
    x, z = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))
    points = np.stack([x, np.full_like(x, y), z], axis=1)
    return points, np.tile(-Y_AXIS, (len(points), 1))


def approach(candidate):
    return candidate.X_WG[:3, 2]


def closing_axis(candidate):
    return candidate.X_WG[:3, 1]


def test_a_thin_bar_is_grasped_across_at_its_width():
    bar, normals = box_surface([0.2, 0.02, 0.02])
    candidates = sample_antipodal_grasps(bar, np.random.default_rng(0), normals_W=normals)
    widths = np.array([c.width for c in candidates])
    assert np.all(widths >= 0.0195) and np.all(widths <= 0.0285)  # across faces, or diagonally at edges
    for c in candidates[:20]:
        assert c.width == pytest.approx(0.02, abs=1e-3)
        assert abs(closing_axis(c) @ X_AXIS) < 1e-6  # never along the bar
        np.testing.assert_allclose(c.X_WG[1:3, 3], 0.0, atol=2e-3)  # TCP on the bar's centre line
        R = c.X_WG[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
    assert candidates[0].score >= candidates[-1].score


def test_a_block_is_grasped_only_across_its_narrow_side():
    block, normals = box_surface([0.10, 0.04, 0.10])
    candidates = sample_antipodal_grasps(block, np.random.default_rng(1), normals_W=normals)
    cos_cone = np.cos(np.arctan(GraspSamplerConfig().friction_coefficient))
    across_y = [abs(closing_axis(c) @ Y_AXIS) for c in candidates]
    # Never across the 0.1 m sides: straight across y, or tilted (seeds on edges) within the cone.
    assert min(across_y) >= cos_cone
    assert np.mean(np.array(across_y) > 0.999) > 0.5
    for c in candidates:
        assert 0.04 - 2e-3 <= c.width <= 0.04 / cos_cone
        if abs(closing_axis(c) @ Y_AXIS) > 0.999:
            assert c.width == pytest.approx(0.04, abs=2e-3)


def test_a_block_wider_than_the_hand_has_no_grasp():
    block, normals = box_surface([0.10, 0.12, 0.10], spacing=0.003)
    with pytest.raises(
        GraspError,
        match=rf"no antipodal grasp survived from {GraspSamplerConfig().num_seeds} seeds: \d+ seeds found no "
        r"opposite surface within the 0\.080 m opening",
    ):
        sample_antipodal_grasps(block, np.random.default_rng(0), normals_W=normals)


def test_grasps_into_a_wall_are_rejected():
    bar, bar_normals = box_surface([0.2, 0.02, 0.02])
    wall, wall_normals = wall_behind_bar()
    p_WC = np.array([0.0, -0.01, 0.0])  # on the handle's front face
    free = sample_antipodal_grasps(bar, np.random.default_rng(2), normals_W=bar_normals, p_WC=p_WC)
    assert any(approach(c) @ Y_AXIS < -0.3 for c in free)  # without the wall: reached from behind too
    assert any(abs(closing_axis(c) @ Y_AXIS) > 0.9 for c in free)  # and pinched front to back
    cloud = np.concatenate([bar, wall])
    normals = np.concatenate([bar_normals, wall_normals])
    blocked = sample_antipodal_grasps(cloud, np.random.default_rng(2), normals_W=normals, p_WC=p_WC)
    assert len(blocked) < len(free)
    for c in blocked:
        assert approach(c) @ Y_AXIS > 0.3  # only from the front, towards the wall
        assert abs(closing_axis(c) @ Y_AXIS) < 0.9  # a finger behind the bar would be in the wall


def single_view_handle():
    """A bar handle in front of a cabinet front, as a camera in front and above sees it: only the
    bar's front (-y) and top (+z) faces and the wall's front."""
    bar, bar_normals = box_surface([0.2, 0.02, 0.02])
    seen = (bar_normals[:, 1] < -0.5) | (bar_normals[:, 2] > 0.5)
    wall, wall_normals = wall_behind_bar()
    return np.concatenate([bar[seen], wall]), np.concatenate([bar_normals[seen], wall_normals])


def test_a_single_view_handle_has_no_antipodal_grasp_but_enclosing_ones():
    cloud, normals = single_view_handle()
    p_WC = np.array([0.0, -0.01, 0.0])
    with pytest.raises(GraspError, match="no antipodal grasp survived"):
        sample_antipodal_grasps(cloud, np.random.default_rng(0), normals_W=normals, p_WC=p_WC)
    viewpoint = np.array([0.0, -0.5, 0.3])
    candidates = sample_enclosing_grasps(
        cloud, np.random.default_rng(0), normals_W=normals, p_WC=p_WC, viewpoint_W=viewpoint
    )
    assert {c.kind for c in candidates} == {"enclosing"}
    for c in candidates:
        # Across the bar, within one rotation step (180 / 8 deg) at its edges, never along it.
        assert abs(closing_axis(c) @ X_AXIS) <= np.sin(np.pi / 8) + 1e-9
        assert abs(closing_axis(c) @ Y_AXIS) < 0.9  # no finger in the wall
        assert 0.0195 <= c.width <= 0.0285 + 0.004 * 2  # the bar's side, or its diagonal at an edge
        assert approach(c) @ Y_AXIS > 0.3  # from the front
    straight = [c for c in candidates if approach(c) @ Y_AXIS > 0.999]
    assert len(straight) > 0
    for c in straight:  # pads centred on the bar, half a pad behind its front face
        assert abs(closing_axis(c) @ Z_AXIS) > 0.999
        assert c.width == pytest.approx(0.02, abs=1e-3)
        np.testing.assert_allclose(c.X_WG[1:3, 3], [0.0, 0.0], atol=1.5e-3)
        np.testing.assert_allclose(c.pregrasp_pose(0.1)[:3, 3], c.X_WG[:3, 3] - 0.1 * Y_AXIS, atol=1e-9)


def test_sample_grasps_merges_both_kinds_and_reports_both_failures():
    bar, normals = box_surface([0.2, 0.02, 0.02])
    config = GraspSamplerConfig(num_seeds=60)
    merged = sample_grasps(
        bar, np.random.default_rng(4), normals_W=normals, p_WC=[0.0, -0.01, 0.0], config=config
    )
    assert {c.kind for c in merged} == {"antipodal", "enclosing"}
    bins = np.array([c.distance_to_contact // config.distance_resolution for c in merged])
    assert np.all(np.diff(bins) >= 0)
    table, table_normals = wall_behind_bar(y=0.0)  # a flat expanse, grasped far from its edges
    with pytest.raises(
        GraspError,
        match="no antipodal grasp survived.* / no enclosing grasp survived.* collided with the cloud",
    ):
        sample_grasps(
            table, np.random.default_rng(0), normals_W=table_normals, p_WC=np.zeros(3), config=config
        )


def test_candidates_are_ranked_by_distance_to_the_contact_point():
    bar, normals = box_surface([0.2, 0.02, 0.02])
    config = GraspSamplerConfig(contact_radius=0.05, distance_resolution=0.005)
    for x_contact in (0.06, -0.03):
        p_WC = np.array([x_contact, -0.01, 0.0])
        candidates = sample_antipodal_grasps(
            bar, np.random.default_rng(3), normals_W=normals, p_WC=p_WC, config=config
        )
        distances = np.array([c.distance_to_contact for c in candidates])
        assert np.all(distances <= 0.05)
        np.testing.assert_allclose(distances, [np.linalg.norm(c.X_WG[:3, 3] - p_WC) for c in candidates])
        bins = (distances // 0.005).astype(int)
        assert np.all(np.diff(bins) >= 0)
        assert distances[0] < 0.015  # the bar's axis is 0.01 m behind the contact
        assert candidates[0].X_WG[0, 3] == pytest.approx(x_contact, abs=0.005)
        for first, second in zip(candidates, candidates[1:], strict=False):
            if first.distance_to_contact // 0.005 == second.distance_to_contact // 0.005:
                assert first.score >= second.score


def test_sampling_is_deterministic_given_the_generator():
    bar, normals = box_surface([0.2, 0.02, 0.02])
    config = GraspSamplerConfig(num_seeds=40)
    first = sample_antipodal_grasps(bar, np.random.default_rng(5), normals_W=normals, config=config)
    again = sample_antipodal_grasps(bar, np.random.default_rng(5), normals_W=normals, config=config)
    other = sample_antipodal_grasps(bar, np.random.default_rng(6), normals_W=normals, config=config)
    assert len(first) == len(again)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.X_WG, b.X_WG)
    assert not np.array_equal(np.array([c.X_WG for c in first[:5]]), np.array([c.X_WG for c in other[:5]]))


def test_unusable_clouds_raise_grasp_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(GraspError, match="empty"):
        sample_antipodal_grasps(np.zeros((0, 3)), rng, normals_W=np.zeros((0, 3)))
    cloud = np.zeros((10, 3))
    cloud[3] = np.nan
    with pytest.raises(GraspError, match="1 non-finite points"):
        sample_antipodal_grasps(cloud, rng, viewpoint_W=np.zeros(3))
    with pytest.raises(GraspError, match="viewpoint_W"):
        sample_antipodal_grasps(np.zeros((10, 3)), rng)
    with pytest.raises(GraspError, match="must match"):
        sample_antipodal_grasps(np.zeros((10, 3)), rng, normals_W=np.ones((9, 3)))
    bar, normals = box_surface([0.2, 0.02, 0.02])
    with pytest.raises(GraspError, match="no cloud point lies within"):
        sample_antipodal_grasps(bar, rng, normals_W=normals, p_WC=[5.0, 0.0, 0.0])


def test_grasps_exist_on_a_real_tabletop_frame(real_rgbd_dir):
    scipy_io = pytest.importorskip("scipy.io")
    frame = real_rgbd_dir / "graspnet-tabletop"
    meta = scipy_io.loadmat(frame / "meta.mat")
    intrinsics = CameraIntrinsics.from_matrix(meta["intrinsic_matrix"], 1280, 720)
    cloud_C, _ = depth_to_point_cloud(intrinsics, load_depth_image(str(frame / "depth.png")))
    p_CO = meta["poses"][:, 3, 6]  # object 6's centre in the camera frame
    crop = cloud_C[np.linalg.norm(cloud_C - p_CO, axis=1) < 0.15]
    candidates = sample_grasps(crop, np.random.default_rng(0), viewpoint_W=np.zeros(3), p_WC=p_CO)
    assert {c.kind for c in candidates} == {"antipodal", "enclosing"}
    for c in candidates:
        assert 0.0 < c.width <= HAND_OPENING_MAX
        assert c.distance_to_contact <= 0.05
        assert approach(c) @ (c.X_WG[:3, 3] / np.linalg.norm(c.X_WG[:3, 3])) > 0.0  # away from the camera
