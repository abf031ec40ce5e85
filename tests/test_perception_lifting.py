"""3D lifting on synthetic depth (planes, a box) and on real RealSense frames."""

import numpy as np
import pytest
from PIL import Image

from ram_drake.geometry import (
    CameraIntrinsics,
    depth_to_point_cloud,
    estimate_normals,
    project_points,
    voxel_downsample,
)
from ram_drake.perception.errors import DepthError, PerceptionError
from ram_drake.perception.lifting import (
    LiftingConfig,
    candidate_directions,
    cluster_normals,
    estimate_support_normal,
    lift_affordance,
    lifting_for_contact,
    nearest_valid_depth_pixel,
)
from ram_drake.perception.transfer import Affordance2D

INTRINSICS = CameraIntrinsics(160, 120, 150.0, 150.0, 79.5, 59.5)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) ray directions with z = 1."""
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    return np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones(u.shape)], axis=-1
    )


def plane_depth(normal_C, point_C, intrinsics=INTRINSICS) -> np.ndarray:
    """Depth (z) of the plane through point_C with normal normal_C, seen by every pixel."""
    r = rays(intrinsics)
    with np.errstate(divide="ignore"):
        z = (np.asarray(normal_C) @ np.asarray(point_C)) / (r @ np.asarray(normal_C))
    return np.where(z > 0, z, 0.0).astype(np.float32)


def box_depth() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box 1 m ahead, yawed 30 deg, on a table: depth, the front face's normal and a pixel on it."""
    yaw = np.deg2rad(30.0)
    front = np.array([np.sin(yaw), 0.0, -np.cos(yaw)])  # faces the camera, turned toward +x
    side = np.array([-np.cos(yaw), 0.0, -np.sin(yaw)])
    centre = np.array([0.0, -0.15, 1.0])  # above the optical axis: image directions differ in v
    half = 0.2
    r = rays(INTRINSICS)
    depth = np.zeros(r.shape[:2])
    best = np.full(r.shape[:2], np.inf)
    for normal, tangent in ((front, side), (side, front)):
        face_point = centre + half * normal
        z = (normal @ face_point) / (r @ normal)
        p = r * z[..., None]
        local = p - face_point
        inside = (np.abs(local @ tangent) <= half) & (np.abs(local[..., 1]) <= half) & (z > 0)
        closer = inside & (z < best)
        best[closer] = z[closer]
    depth = np.where(np.isfinite(best), best, 0.0)
    table = plane_depth(unit([0.0, -1.0, -0.1]), [0.0, 0.2, 1.0])
    depth = np.where(depth > 0, depth, table).astype(np.float32)
    (contact_uv,) = project_points(INTRINSICS, (centre + half * front + [-0.05, -0.05, 0.0])[None])
    return depth, front, contact_uv


FRONT_CENTRE = np.array([0.0, -0.15, 1.0]) + 0.2 * np.array([0.5, 0.0, -np.sqrt(0.75)])


def affordance_at(contact_uv, direction_uv) -> Affordance2D:
    contact_uv = np.asarray(contact_uv, dtype=float)
    return Affordance2D(
        contact_uv=contact_uv,
        direction_uv=unit(direction_uv),
        waypoints_uv=np.stack([contact_uv, contact_uv + unit(direction_uv)]),
        similarity=np.ones(2),
        inliers=np.ones(2, bool),
        inlier_count=2,
        inlier_ratio=1.0,
    )


def image_direction(p_C, direction_C, length=0.05, intrinsics=INTRINSICS) -> np.ndarray:
    uv = project_points(intrinsics, np.stack([p_C, p_C + length * direction_C]))
    return unit(uv[1] - uv[0])


def image_angle_deg(lifted, direction_uv, intrinsics=INTRINSICS) -> float:
    """Angle between tau2D and the image of tau3D at c3D, projected here (not by lift_affordance)."""
    projected = image_direction(lifted.contact_C, lifted.direction_C, intrinsics=intrinsics)
    return float(np.degrees(np.arccos(np.clip(projected @ unit(direction_uv), -1.0, 1.0))))


def test_plane_normals_cluster_to_the_plane_normal():
    normal = unit([0.3, -0.2, -1.0])
    depth = plane_depth(normal, [0.0, 0.0, 1.0])
    cloud, _ = depth_to_point_cloud(INTRINSICS, depth)
    normals = estimate_normals(cloud[::3], np.zeros(3), radius=0.1)
    assert np.all(normals @ normal > 0.999)  # oriented toward the camera, all the same
    centres, counts = cluster_normals(normals, clusters=5, fit_stride=5, seed=0)
    assert np.all(centres @ normal > 0.999) and counts.sum() == len(normals)


def test_lifting_a_box_face_returns_its_normal_when_tau2d_points_along_it():
    depth, front, contact_uv = box_depth()
    direction_uv = image_direction(FRONT_CENTRE, front)
    lifted = lift_affordance(affordance_at(contact_uv, direction_uv), depth, INTRINSICS)
    assert np.degrees(np.arccos(lifted.direction_C @ front)) < 5.0
    # 5 cluster centres, their negations and up: the table's normal, estimated from the depth.
    assert len(lifted.candidates_C) == 11
    assert lifted.candidates_C[-1] @ unit([0.0, -1.0, -0.1]) > 0.999
    # tau3D's own image at c3D runs along tau2D (measured 6.2 deg: c3D is off the face's centre), and the
    # reported angle of the chosen candidate is that angle.
    angle = image_angle_deg(lifted, direction_uv)
    assert angle < 10.0 and abs(np.degrees(lifted.angles.min()) - angle) < 0.5
    # c3D is the back-projected contact, on the front face.
    assert abs((lifted.contact_C - FRONT_CENTRE) @ front) < 0.005


def test_lifting_picks_the_pull_direction_opposite_the_camera_facing_normal():
    depth, front, contact_uv = box_depth()
    # tau2D pointing into the face: the negated normal wins (pushing a drawer closed).
    direction_uv = -image_direction(FRONT_CENTRE, front)
    lifted = lift_affordance(affordance_at(contact_uv, direction_uv), depth, INTRINSICS)
    assert lifted.direction_C @ -front > np.cos(np.deg2rad(5.0))


@pytest.mark.parametrize("invalid", [0.0, np.nan, np.inf])
def test_invalid_depth_at_the_contact_uses_the_nearest_valid_pixel(invalid):
    depth, front, contact_uv = box_depth()
    u, v = np.round(contact_uv).astype(int)
    depth[v - 3 : v + 4, u - 3 : u + 4] = invalid
    direction_uv = image_direction(FRONT_CENTRE, front)
    lifted = lift_affordance(affordance_at(contact_uv, direction_uv), depth, INTRINSICS)
    assert 3 <= np.abs(lifted.contact_uv - [u, v]).max() <= 4
    assert np.isfinite(lifted.contact_C).all()
    assert lifted.direction_C @ front > np.cos(np.deg2rad(5.0))


def test_with_a_mask_the_contact_depth_comes_from_the_object():
    depth, front, contact_uv = box_depth()
    object_mask = (depth > 0.5) & (depth < 1.3)  # the box's faces; the table lies further
    row = int(round(contact_uv[1]))
    right_edge = np.nonzero(object_mask[row])[0].max()
    off_object = np.array([right_edge + 8.0, row])  # just right of the box
    assert not object_mask[row, right_edge + 8]
    u, v = nearest_valid_depth_pixel(depth, off_object, 20, object_mask)
    assert object_mask[v, u] and (u, v) == (right_edge, row)
    with pytest.raises(DepthError, match="on the object mask"):
        nearest_valid_depth_pixel(depth, off_object, 3, object_mask)


def test_missing_depth_around_the_contact_is_a_typed_error():
    depth, _, contact_uv = box_depth()
    depth[:, :] = np.nan
    with pytest.raises(DepthError, match="no valid depth"):
        lift_affordance(affordance_at(contact_uv, [1.0, 0.0]), depth, INTRINSICS)
    with pytest.raises(PerceptionError, match="outside"):
        nearest_valid_depth_pixel(depth, np.array([500.0, 10.0]), 5)
    with pytest.raises(PerceptionError, match="intrinsics"):
        lift_affordance(affordance_at(contact_uv, [1.0, 0.0]), depth[:60], INTRINSICS)


def test_crop_shrinks_until_it_holds_a_workable_number_of_points():
    depth, front, contact_uv = box_depth()
    config = LiftingConfig(crop_max_points=500)
    lifted = lift_affordance(affordance_at(contact_uv, [1.0, 0.0]), depth, INTRINSICS, config=config)
    assert lifted.crop_radius_m < 0.2 and lifted.crop_points <= 500


def graspnet_frame(real_rgbd_dir):
    folder = real_rgbd_dir / "graspnet-tabletop"
    depth = np.asarray(Image.open(folder / "depth.png")).astype(np.float32) / 1000.0
    K = np.array([[631.549, 0.0, 638.435], [0.0, 631.208, 366.499], [0.0, 0.0, 1.0]])
    intrinsics = CameraIntrinsics.from_matrix(K, depth.shape[1], depth.shape[0])
    workspace = np.asarray(Image.open(folder / "workspace_mask.png")) > 0
    return depth, intrinsics, workspace


def table_plane(cloud: np.ndarray) -> np.ndarray:
    """Unit normal (toward the camera) of the dominant plane, by least squares on the lowest points."""
    centred = cloud - cloud.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][2]
    return normal if normal @ -cloud.mean(axis=0) > 0 else -normal


def test_real_table_normals_cluster_to_one_direction(real_rgbd_dir):
    depth, intrinsics, workspace = graspnet_frame(real_rgbd_dir)
    # A bare patch of the green table mat, top left of the image (the objects lie right of it).
    patch = np.zeros_like(workspace)
    patch[20:200, 20:400] = True
    cloud, _ = depth_to_point_cloud(intrinsics, depth, patch)
    plane = table_plane(cloud)
    # As lift_affordance does: a 1 cm voxel grid, then the authors' normal settings.
    cloud = voxel_downsample(cloud, None, 0.01, corner="open3d")[0]
    normals = estimate_normals(cloud, np.zeros(3), radius=0.1)
    angles = np.degrees(np.arccos(np.clip(normals @ plane, -1, 1)))
    assert np.median(angles) < 5.0 and np.mean(angles < 15.0) > 0.9
    centres, counts = cluster_normals(normals, clusters=5, fit_stride=5, seed=0)
    assert np.degrees(np.arccos(centres[0] @ plane)) < 5.0  # the largest cluster is the table's
    assert counts[0] > 0.25 * len(normals)


def test_normals_of_a_few_points_agree_with_every_points_on_a_real_frame(real_rgbd_dir):
    depth, intrinsics, workspace = graspnet_frame(real_rgbd_dir)
    cloud, _ = depth_to_point_cloud(intrinsics, depth, workspace)
    cloud = voxel_downsample(cloud, None, 0.003)[0]  # as the grasp sampler prepares its cloud
    every = estimate_normals(cloud, np.zeros(3), radius=0.015)  # open3d
    seeds = np.random.default_rng(0).choice(len(cloud), 500, replace=False)
    few = estimate_normals(cloud, np.zeros(3), radius=0.015, indices=seeds)  # numpy, as the sampler's
    agreement = np.sum(few * every[seeds], axis=1)
    assert np.all(np.sum(few * -cloud[seeds], axis=1) >= 0)  # towards the camera at the origin
    assert np.mean(agreement > 0.999) > 0.99


def test_lifting_on_real_frames_handles_holes(real_rgbd_dir):
    depth, intrinsics, workspace = graspnet_frame(real_rgbd_dir)
    holes = np.argwhere(~np.isfinite(depth) | (depth <= 0))
    v, u = holes[len(holes) // 2]  # a real hole
    assert depth[v, u] == 0
    affordance = affordance_at([float(u), float(v)], [0.0, -1.0])
    lifted = lift_affordance(affordance, depth, intrinsics, config=LiftingConfig(depth_search_radius_px=40))
    assert np.isfinite(lifted.contact_C).all() and 0.2 < lifted.contact_C[2] < 1.6
    assert np.allclose(np.linalg.norm(lifted.candidates_C, axis=1), 1.0)
    # tau3D's own image at c3D runs along tau2D (up in the image; measured 10.1 deg on this frame).
    angle = image_angle_deg(lifted, [0.0, -1.0], intrinsics)
    assert angle < 15.0 and abs(np.degrees(lifted.angles.min()) - angle) < 0.5


def test_the_support_plane_is_estimated_off_the_object_and_faces_the_camera():
    depth, front, _ = box_depth()
    object_mask = (depth > 0.5) & (depth < 1.3)
    table_normal = unit([0.0, -1.0, -0.1])  # box_depth's table, seen from above its surface
    up = estimate_support_normal(depth, INTRINSICS, object_mask, np.random.default_rng(0))
    assert np.degrees(np.arccos(up @ table_normal)) < 1.0


def test_the_support_plane_of_a_real_frame_is_the_table(real_rgbd_dir):
    depth, intrinsics, workspace = graspnet_frame(real_rgbd_dir)
    patch = np.zeros_like(workspace)
    patch[20:200, 20:400] = True  # the bare table mat (see test_real_table_normals_cluster...)
    plane = table_plane(depth_to_point_cloud(intrinsics, depth, patch)[0])
    up = estimate_support_normal(depth, intrinsics, None, np.random.default_rng(0))
    assert np.degrees(np.arccos(up @ plane)) < 3.0


def test_candidates_gain_up_and_lose_those_pointing_into_the_support():
    up = unit([0.0, -1.0, -0.3])
    centres = np.stack([up, unit([0.0, -0.3, 1.0]), unit([1.0, 0.0, 0.0])])
    candidates, usable = candidate_directions(centres, up, True, 30.0)
    assert len(candidates) == 7 and np.allclose(candidates[-1], up)
    assert not usable[3]  # -up: straight down
    assert usable[[0, 1, 2, 4, 5, 6]].all()  # horizontal ones and up stay
    candidates, usable = candidate_directions(centres, None, True, 30.0)
    assert len(candidates) == 6 and usable.all()  # without up nothing is added or dropped


def test_a_push_lifts_to_neither_up_nor_a_surface_normal_near_it():
    up = unit([0.0, -1.0, -0.3])
    table, front = up, unit([0.0, -0.3, 1.0])  # normals: the table's (up) and a front facing the camera
    config = lifting_for_contact(LiftingConfig(), "push")
    assert lifting_for_contact(LiftingConfig(), "grasp") == LiftingConfig()
    assert not config.support_normal
    candidates, usable = candidate_directions(
        np.stack([table, front]), up, config.support_normal, config.max_descent_deg, config.max_ascent_deg
    )
    assert len(candidates) == 4  # no support normal added
    assert not usable[0] and not usable[2]  # along the table's normal, up or down
    assert usable[1] and usable[3]  # into the front and out of it


def raycast_faces(faces, intrinsics=INTRINSICS) -> np.ndarray:
    """Depth of the nearest of rectangular faces (normal, centre, axis_a, half_a, axis_b, half_b);
    a face with half_a = inf is an unbounded plane."""
    r = rays(intrinsics)
    depth = np.full(r.shape[:2], np.inf)
    for normal, centre, axis_a, half_a, axis_b, half_b in faces:
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (normal @ centre) / (r @ normal)
        local = r * z[..., None] - centre
        inside = (np.abs(local @ axis_a) <= half_a) & (np.abs(local @ axis_b) <= half_b) & (z > 0)
        depth = np.where(inside & (z < depth), z, depth)
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def test_an_ambiguous_image_direction_lifts_to_a_pull_not_a_dive_into_the_table():
    # A camera pitched 45 deg down at a box on a table: on the optical axis, "down" and "towards the
    # camera" (the front's normal) both image straight down; only the first dives into the table.
    pitch = np.deg2rad(45.0)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])
    front = np.array([0.0, np.sin(pitch), -np.cos(pitch)])  # horizontal, towards the camera
    side = np.array([1.0, 0.0, 0.0])
    centre = np.array([0.0, 0.0, 1.0])  # of the front face, on the optical axis
    faces = [
        (front, centre, side, 0.2, up, 0.15),
        (up, centre + 0.15 * up - 0.15 * front, side, 0.2, front, 0.15),
        (up, centre - 0.15 * up, side, np.inf, front, np.inf),  # the table
    ]
    depth = raycast_faces(faces)
    contact = centre + 0.05 * up
    (contact_uv,) = project_points(INTRINSICS, contact[None])
    down_uv = image_direction(contact, -up)
    assert down_uv @ image_direction(contact, front) > 0.99  # the ambiguity
    paper = LiftingConfig(support_normal=False, max_descent_deg=90.0, up_margin_deg=0.0)
    lifted = lift_affordance(affordance_at(contact_uv, down_uv), depth, INTRINSICS, config=paper, up_C=up)
    assert lifted.direction_C @ up < -0.99  # the paper's choice: straight down into the table
    filtered = lift_affordance(affordance_at(contact_uv, down_uv), depth, INTRINSICS, up_C=up)  # defaults
    assert filtered.direction_C @ front > 0.99  # a pull


def test_a_push_moves_the_surface_it_touches_along_that_surface_normal():
    # A door face turned towards the camera's right and, beside it within the crop, a cabinet side
    # turned to its left. tau2D runs left, as the side's normal images: a grasp's lifting (every
    # cluster of the crop) takes the side's normal; a push takes the door's own normal, in the sense
    # that images left (into the door).
    y = np.array([0.0, 1.0, 0.0])
    door, side = unit([0.6, 0.0, -0.8]), unit([-0.7, 0.0, -0.7])
    door_centre, side_centre = np.array([0.0, 0.0, 1.0]), np.array([0.16, 0.0, 0.96])
    faces = [
        (door, door_centre, np.cross(door, y), 0.1, y, 0.15),
        (side, side_centre, np.cross(side, y), 0.06, y, 0.15),
    ]
    depth = raycast_faces(faces)
    (contact_uv,) = project_points(INTRINSICS, door_centre[None])
    tau2d = image_direction(door_centre, side)
    up = -y
    grasp = lift_affordance(affordance_at(contact_uv, tau2d), depth, INTRINSICS, up_C=up)
    assert grasp.direction_C @ side > 0.99
    push_config = lifting_for_contact(LiftingConfig(), "push")
    push = lift_affordance(affordance_at(contact_uv, tau2d), depth, INTRINSICS, config=push_config, up_C=up)
    assert push.direction_C @ -door > 0.99
    assert push.usable.any() and np.all(push.angles[~push.usable] == np.pi)


def test_warm_up_loads_what_the_first_lift_needs():
    """RamPerception warms lifting up when it is built: open3d, which importing lifting leaves
    unloaded, is imported by warm_up."""
    import subprocess
    import sys

    check = "import sys; import ram_drake.perception.lifting as lifting; print('open3d' in sys.modules)"
    for code in (check, f"{check}; lifting.warm_up(); print('open3d' in sys.modules)"):
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert run.stdout.split() == (["False"] if code == check else ["False", "True"])
