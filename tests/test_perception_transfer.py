"""2D transfer: shifted images transfer waypoints by the shift; RANSAC lines in any orientation."""

import numpy as np
import pytest
from test_perception_support import PatchBackend, default_backend, textured_image

from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.transfer import (
    TransferConfig,
    affordance_from_waypoints,
    fit_line_ransac,
    match_waypoints,
    transfer_affordance,
    transfer_box,
)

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
    mask[40:80, 50:90] = True  # the waypoints' matches reach past its right edge
    backend = PatchBackend()
    config = TransferConfig(restrict_to_mask=False, box_margin=0.5)
    features = backend.encode(source).sample(WAYPOINTS)
    affordance = transfer_affordance(features, backend.encode(target), mask, np.random.default_rng(0), config)
    np.testing.assert_allclose(affordance.waypoints_uv, WAYPOINTS + [4, 3], atol=2.0)
    assert not mask[int(affordance.waypoints_uv[-1, 1]), int(affordance.waypoints_uv[-1, 0])]


@pytest.mark.parametrize("direction", [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.6, -0.8)])
def test_ransac_finds_lines_in_any_orientation_with_outliers(direction):
    rng = np.random.default_rng(3)
    direction = np.array(direction)
    points = np.array([50.0, 40.0]) + np.arange(12)[:, None] * 4.0 * direction
    points += rng.normal(0.0, 0.5, points.shape)
    normal = np.array([-direction[1], direction[0]])
    points[3] += 25.0 * normal  # two outliers, well off the line
    points[8] -= 30.0 * normal
    affordance = affordance_from_waypoints(points, np.ones(12), np.random.default_rng(0))
    np.testing.assert_allclose(affordance.direction_uv, direction, atol=0.02)
    assert affordance.inlier_count == 10 and not affordance.inliers[[3, 8]].any()
    # The contact is the first waypoint, projected onto the fitted line.
    offset = affordance.contact_uv - points[0]
    assert abs(offset @ affordance.direction_uv) < 1e-9 and np.linalg.norm(offset) < 2.0


def test_vertical_and_horizontal_motion_give_the_right_direction_end_to_end():
    source, target = shifted_pair(5, -3)
    backend = PatchBackend()
    full = np.ones((HEIGHT, WIDTH), dtype=bool)
    encoded = backend.encode(target)
    for direction in ([0.0, 1.0], [1.0, 0.0]):
        waypoints = np.array([60.0, 40.0]) + np.arange(8)[:, None] * 6.0 * np.array(direction)
        features = backend.encode(source).sample(waypoints)
        affordance = transfer_affordance(features, encoded, full, np.random.default_rng(0), TransferConfig())
        np.testing.assert_allclose(affordance.direction_uv, direction, atol=0.05)
        np.testing.assert_allclose(affordance.contact_uv, waypoints[0] + [5, -3], atol=2.0)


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
