"""2D transfer: shifted images transfer waypoints by the shift; RANSAC lines in any orientation."""

import itertools
import math

import numpy as np
import pytest

from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.transfer import (
    EXHAUSTIVE_RATIO,
    SourceAffordance,
    TransferConfig,
    affordance_from_waypoints,
    choose_source,
    cycle_distance,
    fit_line_ransac,
    fit_local_map,
    line_samples,
    match_waypoints,
    transfer_affordance,
    transfer_box,
)
from tests.doubles.perception import PatchBackend, default_backend, textured_image

HEIGHT, WIDTH, BORDER = 120, 160, 32
WAYPOINTS = np.array([[56.0, 48.0], [66.0, 53.0], [76.0, 58.0], [86.0, 63.0], [96.0, 68.0]])


@pytest.fixture(scope="session")
def default():
    return default_backend()


def shifted_pair(dx: int, dy: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A source crop and the same scene moved by (dx, dy) pixels (content at p goes to p + d)."""
    big = textured_image(HEIGHT + 2 * BORDER, WIDTH + 2 * BORDER, seed)
    source = big[BORDER : BORDER + HEIGHT, BORDER : BORDER + WIDTH]
    target = big[BORDER - dy : BORDER - dy + HEIGHT, BORDER - dx : BORDER - dx + WIDTH]
    return source, target


def transferred(backend, source, target, waypoints=WAYPOINTS):
    full = np.ones((HEIGHT, WIDTH), dtype=bool)
    source_features = backend.encode(source).sample(waypoints)
    return match_waypoints(source_features, backend.encode(target), transfer_box(full), full)[0]


@pytest.mark.parametrize("shift", [(7, 4), (-9, 5), (12, -6), (0, 0)])
def test_patch_backend_transfers_every_waypoint_by_the_shift(shift):
    source, target = shifted_pair(*shift)
    uv = transferred(PatchBackend(), source, target)
    np.testing.assert_allclose(uv, WAYPOINTS + shift, atol=2.0)


@pytest.mark.parametrize("shift", [(8, 16), (-16, 8), (24, -8)])
def test_default_backend_transfers_every_waypoint_by_the_shift(default, shift):
    # Shifts on the finest level's stride (8 px) keep every level's sampling in phase.
    source, target = shifted_pair(*shift)
    uv = transferred(default, source, target)
    np.testing.assert_allclose(uv, WAYPOINTS + shift, atol=2.0)


def test_default_backend_sub_stride_shift_is_within_half_a_stride(default):
    # Between stride-8 sampling phases the hypercolumn aliases: measured errors 1-4 px.
    source, target = shifted_pair(-9, 5)
    uv = transferred(default, source, target)
    assert np.abs(uv - (WAYPOINTS + [-9, 5])).max() <= 5.0


def test_restricting_to_the_mask_keeps_matches_on_the_object():
    source, target = shifted_pair(0, 0)
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    mask[60:100, 100:150] = True  # the waypoints' true matches lie off this mask
    backend = PatchBackend()
    features = backend.encode(source).sample(WAYPOINTS)
    uv, _ = match_waypoints(features, backend.encode(target), transfer_box(mask), mask)
    assert mask[uv[:, 1].astype(int), uv[:, 0].astype(int)].all()


def test_without_the_mask_restriction_a_grown_box_finds_matches_off_the_object():
    source, target = shifted_pair(4, 3)
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    # The contact's true match (56, 48) + (4, 3) lies left of this mask, inside its box grown by 0.5;
    # the last waypoints' matches reach past its right edge.
    mask[40:80, 64:100] = True
    backend = PatchBackend()
    features = backend.encode(source).sample(WAYPOINTS)
    encoded = backend.encode(target)
    config = TransferConfig(restrict_to_mask=False, box_margin=0.5, trajectory="match")
    affordance = transfer_affordance(
        SourceAffordance(features), encoded, mask, np.random.default_rng(0), config
    )
    np.testing.assert_allclose(affordance.waypoints_uv, WAYPOINTS + [4, 3], atol=2.0)
    assert not mask[int(affordance.waypoints_uv[-1, 1]), int(affordance.waypoints_uv[-1, 0])]
    u, v = affordance.contact_uv.round().astype(int)
    assert not mask[v, u]  # found off the object
    restricted = TransferConfig(restrict_to_mask=True, box_margin=0.5, trajectory="match")
    affordance = transfer_affordance(
        SourceAffordance(features), encoded, mask, np.random.default_rng(0), restricted
    )
    u, v = affordance.contact_uv.round().astype(int)
    assert mask[v, u]  # held to the object


def test_matching_keeps_the_contact_on_the_object_while_the_trajectory_leaves_it():
    # A pull: the contact is on the object, the hand's later positions lie off it (here: beyond the
    # mask's right edge). Forcing every waypoint onto the mask would fold the motion back onto it.
    source, target = shifted_pair(4, 3)
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    mask[35:75, 45:85] = True  # holds the contact (56, 48) + (4, 3), not the last waypoints
    backend = PatchBackend()
    features = backend.encode(source).sample(WAYPOINTS)
    config = TransferConfig(trajectory="match")
    affordance = transfer_affordance(
        SourceAffordance(features), backend.encode(target), mask, np.random.default_rng(0), config
    )
    u, v = affordance.contact_uv.round().astype(int)
    assert mask[v, u]
    np.testing.assert_allclose(affordance.waypoints_uv, WAYPOINTS + [4, 3], atol=2.0)
    expected = (WAYPOINTS[-1] - WAYPOINTS[0]) / np.linalg.norm(WAYPOINTS[-1] - WAYPOINTS[0])
    assert affordance.direction_uv @ expected > 0.99


@pytest.mark.parametrize("direction", [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.6, -0.8)])
def test_ransac_finds_lines_in_any_orientation_with_outliers(direction):
    rng = np.random.default_rng(3)
    direction = np.array(direction)
    points = np.array([50.0, 40.0]) + np.arange(12)[:, None] * 4.0 * direction
    points += rng.normal(0.0, 0.5, points.shape)
    normal = np.array([-direction[1], direction[0]])
    points[3] += 25.0 * normal  # two outliers, well off the line
    points[8] -= 30.0 * normal
    every = TransferConfig(direction_waypoints=0)  # the line through all waypoints
    affordance = affordance_from_waypoints(points, np.ones(12), np.random.default_rng(0), every)
    np.testing.assert_allclose(affordance.direction_uv, direction, atol=0.02)
    assert affordance.inlier_count == 10 and not affordance.inliers[[3, 8]].any()
    # The contact is the first waypoint itself (the line gives only the direction).
    np.testing.assert_array_equal(affordance.contact_uv, points[0])


def test_the_contact_is_the_matched_pixel_not_its_projection_onto_the_line():
    # Waypoints on u + v = 60 and a contact 2 px off that line at the image's left edge: an inlier,
    # whose projection onto the line (-1.5, 61.5) would lie outside the image.
    points = np.array([[0.0, 63.0], [10.0, 50.0], [20.0, 40.0], [30.0, 30.0], [40.0, 20.0]])
    every = TransferConfig(direction_waypoints=0)
    affordance = affordance_from_waypoints(points, np.ones(5), np.random.default_rng(0), every)
    assert affordance.inliers[0]
    np.testing.assert_array_equal(affordance.contact_uv, [0.0, 63.0])
    np.testing.assert_allclose(affordance.direction_uv, np.array([1.0, -1.0]) / np.sqrt(2), atol=0.05)


def test_vertical_and_horizontal_motion_give_the_right_direction_end_to_end():
    source, target = shifted_pair(5, -3)
    backend = PatchBackend()
    full = np.ones((HEIGHT, WIDTH), dtype=bool)
    encoded = backend.encode(target)
    for direction in ([0.0, 1.0], [1.0, 0.0]):
        waypoints = np.array([60.0, 40.0]) + np.arange(8)[:, None] * 6.0 * np.array(direction)
        features = backend.encode(source).sample(waypoints)
        affordance = transfer_affordance(
            SourceAffordance(features),
            encoded,
            full,
            np.random.default_rng(0),
            TransferConfig(trajectory="match"),
        )
        np.testing.assert_allclose(affordance.direction_uv, direction, atol=0.05)
        np.testing.assert_allclose(affordance.contact_uv, waypoints[0] + [5, -3], atol=2.0)


def test_a_line_fit_over_few_points_lists_its_samples_and_fits_what_drawing_them_fits():
    """With no more distinct pairs than trials / EXHAUSTIVE_RATIO the RANSAC lists the pairs instead
    of drawing them: the same line and inliers as a RANSAC that draws (every pair gets drawn)."""
    rng = np.random.default_rng(3)
    for n in (3, 4, 5, 6):
        pairs = math.comb(n, 2)
        for _ in range(20):
            # Waypoints near a line (1.5 px noise), the last one an outlier when there are 4 or more.
            direction = rng.normal(size=2)
            points = 40 + np.arange(n)[:, None] * 12 * direction / np.linalg.norm(direction)
            points += rng.normal(0, 1.5, (n, 2))
            if n >= 4:
                points[-1] += rng.choice([-1, 1], 2) * rng.uniform(20, 40, 2)
            listed = fit_line_ransac(points, np.random.default_rng(0), trials=pairs * EXHAUSTIVE_RATIO)
            drawn = fit_line_ransac(points, np.random.default_rng(0), trials=pairs * EXHAUSTIVE_RATIO - 1)
            np.testing.assert_array_equal(listed[2], drawn[2])
            np.testing.assert_allclose(np.abs(listed[1] @ drawn[1]), 1.0, atol=1e-12)
    listed_pairs = list(line_samples(4, 2, 120, np.random.default_rng(0)))
    assert listed_pairs == list(itertools.combinations(range(4), 2))


def test_degenerate_inputs_raise_typed_errors():
    with pytest.raises(PerceptionError, match="coincide"):
        fit_line_ransac(np.full((5, 2), 3.0), np.random.default_rng(0))
    with pytest.raises(PerceptionError, match="at least 2"):
        fit_line_ransac(np.zeros((1, 2)), np.random.default_rng(0))
    encoded = PatchBackend().encode(textured_image(40, 40, 0))
    with pytest.raises(PerceptionError, match="channels"):
        match_waypoints(np.zeros((3, 7)), encoded, (-0.5, -0.5, 39.5, 39.5))
    mask = np.zeros((40, 40), dtype=bool)
    mask[0, 0] = True
    with pytest.raises(PerceptionError, match="no pixel inside"):
        match_waypoints(np.zeros((3, 75)), encoded, (10.5, 10.5, 20.5, 20.5), mask)


def living_room_frame(folder, index: int) -> tuple[np.ndarray, np.ndarray]:
    from PIL import Image

    with Image.open(folder / "color" / f"{index:05d}.jpg") as color:
        rgb = np.asarray(color.convert("RGB"))
    with Image.open(folder / "depth" / f"{index:05d}.png") as depth:
        return rgb, np.asarray(depth).astype(np.float32) / 1000.0


def test_default_backend_follows_real_camera_motion(real_rgbd_dir, default):
    """Open3D living room, frame 0 -> frame 4: ground truth by warping with depth and the poses."""
    from ram_drake.geometry import (
        CameraIntrinsics,
        back_project,
        invert_pose,
        project_points,
        transform_points,
    )

    folder = real_rgbd_dir / "open3d-living-room"
    lines = (folder / "trajectory.log").read_text().split("\n")
    X_W = [
        np.array([[float(x) for x in lines[5 * i + 1 + row].split()] for row in range(4)]) for i in range(5)
    ]
    intrinsics = CameraIntrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    rgb0, depth0 = living_room_frame(folder, 0)
    rgb4, depth4 = living_room_frame(folder, 4)
    uv0 = (
        np.stack(np.meshgrid(np.arange(40, 600, 40), np.arange(40, 440, 40)), -1).reshape(-1, 2).astype(float)
    )
    z0 = depth0[uv0[:, 1].astype(int), uv0[:, 0].astype(int)]
    uv0, z0 = uv0[z0 > 0], z0[z0 > 0]
    p4 = transform_points(invert_pose(X_W[4]) @ X_W[0], back_project(intrinsics, uv0, z0))
    uv4 = project_points(intrinsics, p4)
    inside = intrinsics.contains(uv4)
    rounded = np.clip(np.round(uv4).astype(int), 0, [639, 479])
    visible = inside & (np.abs(depth4[rounded[:, 1], rounded[:, 0]] - p4[:, 2]) < 0.03)  # not occluded
    uv0, uv4 = uv0[visible], uv4[visible]
    assert len(uv0) > 100
    full = np.ones((480, 640), dtype=bool)
    matched, _ = match_waypoints(default.encode(rgb0).sample(uv0), default.encode(rgb4), transfer_box(full))
    error = np.linalg.norm(matched - uv4, axis=1)
    motion = np.linalg.norm(uv4 - uv0, axis=1)  # the error of assuming no motion
    # Measured: median 3.3 px (the points move 12 px on average), 82% within 8 px.
    assert np.median(error) < 5.0 and np.mean(error < 8.0) > 0.7
    assert np.median(error) < 0.5 * np.median(motion)


def context_of(backend, image, mask, contact):
    """A SourceAffordance's context as memory_features caches it."""
    from ram_drake.perception.memory_features import contact_context_pixels

    uv = contact_context_pixels(mask, contact, np.random.default_rng(0))
    return uv, backend.encode(image).sample(uv)


def test_displacement_carries_a_trajectory_that_leaves_the_object_over_featureless_background():
    # A lift: the contact is on the object, the hand's later positions over flat background, where
    # matching each waypoint finds nothing; carried over as displacements they keep their course.
    source, target = shifted_pair(4, 3)
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    mask[35:75, 45:85] = True  # holds the contact (56, 48) + (4, 3), not the later waypoints
    target = target.copy()
    target[~mask] = 128
    lift = np.array([[56.0, 48.0], [57.0, 40.0], [58.0, 32.0], [59.0, 24.0], [60.0, 16.0]])  # up
    backend = PatchBackend()
    features = backend.encode(source).sample(lift)
    encoded = backend.encode(target)
    rng = np.random.default_rng(0)
    matched = transfer_affordance(
        SourceAffordance(features), encoded, mask, rng, TransferConfig(trajectory="match")
    )
    up = unit_vector(lift[-1] - lift[0])
    assert matched.direction_uv @ up < 0.9  # the paper's matching loses the lift
    for local_map in ("identity", "similarity"):
        source_mask = np.roll(mask, (-3, -4), axis=(0, 1))  # the object where the source shows it
        context_uv, context_features = context_of(backend, source, source_mask, lift[0])
        source_affordance = SourceAffordance(features, lift, context_uv, context_features)
        config = TransferConfig(trajectory="displacement", local_map=local_map)
        carried = transfer_affordance(source_affordance, encoded, mask, rng, config)
        np.testing.assert_allclose(carried.contact_uv, lift[0] + [4, 3], atol=1.0)
        np.testing.assert_allclose(carried.waypoints_uv, lift + [4, 3], atol=1.5)
        assert carried.direction_uv @ up > 0.999


def unit_vector(v):
    return np.asarray(v, float) / np.linalg.norm(v)


@pytest.mark.parametrize("kind", ["similarity", "affine"])
def test_local_maps_are_recovered_from_correspondences_with_outliers(kind):
    rng = np.random.default_rng(2)
    source = rng.uniform(0, 100, (40, 2))
    angle, scale = np.deg2rad(20.0), 1.2
    A = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    if kind == "affine":
        A = A @ np.array([[1.0, 0.15], [0.0, 0.9]])
    target = source @ A.T + [5.0, -3.0] + rng.normal(0, 0.3, source.shape)
    target[:12] = rng.uniform(0, 100, (12, 2))  # 30% wrong matches
    fitted, t, inliers = fit_local_map(source, target, kind, np.random.default_rng(0), threshold=3.0)
    np.testing.assert_allclose(fitted, A, atol=0.02)
    np.testing.assert_allclose(t, [5.0, -3.0], atol=0.5)
    assert inliers[12:].all() and inliers[:12].sum() <= 1


def test_the_direction_can_come_from_the_first_waypoints_of_an_arc():
    # A door's handle: the arc starts along +u and bends down; the chord of the whole arc points
    # 45 deg down, its first steps along +u.
    angles = np.linspace(0.0, np.pi / 2, 10)
    arc = np.stack([100 * np.sin(angles), 100 * (1 - np.cos(angles))], 1) + 10
    whole = affordance_from_waypoints(
        arc,
        np.ones(10),
        np.random.default_rng(0),
        TransferConfig(ransac_threshold_px=50, direction_waypoints=0),
    )
    start = affordance_from_waypoints(
        arc, np.ones(10), np.random.default_rng(0), TransferConfig(direction_waypoints=2)
    )
    assert np.degrees(np.arccos(whole.direction_uv @ [1.0, 0.0])) > 30.0
    assert np.degrees(np.arccos(start.direction_uv @ [1.0, 0.0])) < 12.0
    assert start.inliers[3:].sum() == 0  # only the first three waypoints took part


def test_the_cycle_consistent_record_is_chosen_over_a_better_ranked_inconsistent_one():
    source, target = shifted_pair(6, -4)
    full = np.ones((HEIGHT, WIDTH), dtype=bool)
    backend = PatchBackend()
    encoded = backend.encode(target)
    contact = WAYPOINTS[0]
    right = SourceAffordance(
        backend.encode(source).sample(WAYPOINTS), WAYPOINTS, *context_of(backend, source, full, contact)
    )
    other = textured_image(HEIGHT, WIDTH, seed=9)  # another scene: its contact has no true match
    wrong = SourceAffordance(
        backend.encode(other).sample(WAYPOINTS), WAYPOINTS, *context_of(backend, other, full, contact)
    )
    choice = choose_source([wrong, right], encoded, full, TransferConfig(candidate_records=2))
    assert choice.index == 1 and choice.cycle_px[1] == 0.0 and choice.cycle_px[0] > 8.0
    np.testing.assert_allclose(choice.contacts_uv[1], contact + [6, -4], atol=1.0)
    assert cycle_distance(right, encoded.sample((contact + [6, -4])[None])[0]) == 0.0
    # No consistent candidate: the best-ranked one stays.
    assert choose_source([wrong, wrong], encoded, full, TransferConfig(candidate_records=2)).index == 0
