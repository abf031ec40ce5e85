"""Robot, HOI and custom sources: known-answer extraction on small synthetic data, and bad inputs."""

import dataclasses

import numpy as np
import pytest

from ram_drake.geometry import CameraIntrinsics, invert_pose, project_points, transform_points
from ram_drake.memory.object_names import object_name_from_task
from ram_drake.memory.record import RecordError
from ram_drake.memory.sources.custom import (
    extract_custom_record,
    interpolate_waypoints,
    load_mask_image,
    load_rgb_image,
)
from ram_drake.memory.sources.extraction import ExtractedRecord, SourceDataError, ingest_files
from ram_drake.memory.sources.hoi import (
    HoiSequence,
    extract_hoi_record,
    load_hoi_sequence,
    save_hoi_sequence,
)
from ram_drake.memory.sources.robot import (
    RobotEpisode,
    RobotExtractionSettings,
    extract_robot_record,
    load_robot_episode,
    save_robot_episode,
)
from ram_drake.memory.store import MemoryStore

WIDTH, HEIGHT = 64, 48
INTRINSICS = CameraIntrinsics(WIDTH, HEIGHT, fx=80.0, fy=82.0, cx=31.5, cy=23.25)


def camera_pose() -> np.ndarray:
    """X_WC: a camera 1.2 m from the world origin, pitched by 20 degrees, looking at the scene (+z_C)."""
    angle = np.deg2rad(20.0)
    R_WC = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(angle), -np.sin(angle)], [0.0, np.sin(angle), np.cos(angle)]]
    )
    X_WC = np.eye(4)
    X_WC[:3, :3] = R_WC
    X_WC[:3, 3] = [0.1, -0.05, -1.2]
    return X_WC


def world_from_pixels(uv: np.ndarray, depth: float, X_WC: np.ndarray) -> np.ndarray:
    """World points that the camera sees at pixels uv and depth (m) along its optical axis."""
    uv = np.atleast_2d(uv)
    p_C = np.stack(
        [
            (uv[:, 0] - INTRINSICS.cx) / INTRINSICS.fx * depth,
            (uv[:, 1] - INTRINSICS.cy) / INTRINSICS.fy * depth,
            np.full(len(uv), depth),
        ],
        axis=1,
    )
    return transform_points(X_WC, p_C)


def object_mask() -> np.ndarray:
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    mask[20:40, 30:56] = True  # the object: u in [30, 55], v in [20, 39]
    return mask


def make_episode(k: int = 8, steps: int = 24, **changes) -> RobotEpisode:
    """An episode whose end-effector comes down over the object, closes at step k and pulls along +u.

    Steps 0-2 hover above the object (its projection lies on the mask: frames 0-2 are obscured);
    from step 3 it is to the left of the object, then reaches the contact pixel (40, 30) at step k,
    then moves 1.5 px per step along +u at constant depth (0.9 m): about 17 mm per step.
    """
    X_WC = camera_pose()
    uv = np.zeros((steps, 2))
    uv[:3] = [45.0, 30.0]
    uv[3:k] = np.linspace([10.0, 10.0], [38.0, 29.0], k - 3)
    uv[k:] = [40.0, 30.0] + np.arange(steps - k)[:, None] * np.array([1.5, 0.0])
    gripper = np.where(np.arange(steps) >= k, 1.0, 0.0)
    rgb = np.repeat(np.arange(steps, dtype=np.uint8)[:, None, None, None], HEIGHT, axis=1)
    rgb = np.repeat(np.repeat(rgb, WIDTH, axis=2), 3, axis=3)
    episode = RobotEpisode(
        rgb=rgb,
        K=INTRINSICS.K,
        X_WC=X_WC,
        p_WE=world_from_pixels(uv, 0.9, X_WC),
        gripper=gripper,
        object_mask=object_mask(),
        instruction="Open the top drawer of the desk",
        task="open the drawer",
    )
    return dataclasses.replace(episode, **changes)


def expected_pixels(episode: RobotEpisode, steps) -> np.ndarray:
    p_C = transform_points(invert_pose(episode.X_WC), episode.p_WE[steps])
    return project_points(INTRINSICS, p_C)


def test_robot_contact_is_the_projected_end_effector_when_the_gripper_closes():
    episode = make_episode(k=8)
    record = extract_robot_record(episode, episode_name="episode_0001")
    np.testing.assert_allclose(record.waypoints[0], expected_pixels(episode, [8])[0], atol=1e-6)
    np.testing.assert_allclose(record.waypoints[0], [40.0, 30.0], atol=1e-6)
    # The next 10 steps (all moving), projected into the same frame.
    np.testing.assert_allclose(record.waypoints, expected_pixels(episode, list(range(8, 19))), atol=1e-6)
    assert record.waypoints.shape == (11, 2)
    assert record.provenance["contact_step"] == 8
    assert record.provenance["trajectory_steps"] == list(range(8, 19))
    assert record.task == "open the drawer"
    assert record.object_name == "drawer"
    assert record.source == "robot"
    np.testing.assert_array_equal(record.camera.X_WC, episode.X_WC)
    assert record.camera.intrinsics == INTRINSICS


def test_robot_image_is_the_first_frame_where_the_end_effector_is_off_the_object():
    record = extract_robot_record(make_episode())
    assert record.provenance["image_frame"] == 3  # frames 0-2: the end-effector is over the object
    assert record.provenance["object_unobscured"] is True
    assert np.all(record.image == 3)
    np.testing.assert_array_equal(record.mask, object_mask())


def test_robot_mask_decides_occlusion_when_given():
    robot_mask = np.zeros((24, HEIGHT, WIDTH), dtype=bool)
    robot_mask[:6, 15:45, 25:50] = True  # the arm covers the object in frames 0-5
    record = extract_robot_record(make_episode(robot_mask=robot_mask))
    assert record.provenance["image_frame"] == 6


def test_robot_falls_back_to_the_first_frame_when_always_obscured():
    robot_mask = np.ones((24, HEIGHT, WIDTH), dtype=bool)
    record = extract_robot_record(make_episode(robot_mask=robot_mask))
    assert record.provenance["image_frame"] == 0
    assert record.provenance["object_unobscured"] is False


def test_robot_trajectory_skips_the_grasp_dwell_and_stops_when_the_gripper_stops():
    episode = make_episode(k=8)
    p_WE = episode.p_WE.copy()
    p_WE[9:12] = p_WE[8]  # fingers closing: no motion for 3 steps
    p_WE[12:15] = episode.p_WE[9:12]  # moves 3 steps
    p_WE[15:] = p_WE[14]  # then stays still
    record = extract_robot_record(dataclasses.replace(episode, p_WE=p_WE))
    assert record.provenance["trajectory_steps"] == [8, 12, 13, 14]
    np.testing.assert_allclose(record.waypoints, expected_pixels(episode, [8, 9, 10, 11]), atol=1e-6)


def test_robot_trajectory_ends_when_the_gripper_opens():
    episode = make_episode(k=8)
    gripper = episode.gripper.copy()
    gripper[12:] = 0.0
    record = extract_robot_record(dataclasses.replace(episode, gripper=gripper))
    assert record.provenance["trajectory_steps"] == [8, 9, 10, 11]


def test_robot_trajectory_is_cut_where_it_leaves_the_image():
    record = extract_robot_record(make_episode(k=8, steps=40), RobotExtractionSettings(horizon_steps=20))
    assert len(record.waypoints) == 16  # u = 40 + 1.5 i <= 63 for i <= 15, of 21 steps in the horizon
    assert record.provenance["trajectory_steps"] == list(range(8, 24))


def test_robot_trajectory_is_cut_where_it_passes_behind_the_camera():
    episode = make_episode(k=8)
    p_C = transform_points(invert_pose(episode.X_WC), episode.p_WE)
    p_C[12:, 2] = -0.5
    record = extract_robot_record(dataclasses.replace(episode, p_WE=transform_points(episode.X_WC, p_C)))
    assert record.provenance["trajectory_steps"] == [8, 9, 10, 11]


def test_robot_episode_round_trips_through_its_file_format(tmp_path):
    episode = make_episode()
    save_robot_episode(tmp_path / "episode.npz", episode)
    loaded = load_robot_episode(tmp_path / "episode.npz")
    assert loaded.instruction == episode.instruction and loaded.task == "open the drawer"
    assert loaded.object_name is None and loaded.robot_mask is None
    np.testing.assert_array_equal(
        extract_robot_record(loaded).waypoints, extract_robot_record(episode).waypoints
    )


def with_proprioception(episode: RobotEpisode, joints: int = 7) -> RobotEpisode:
    steps = episode.steps
    rng = np.random.default_rng(0)
    return dataclasses.replace(
        episode,
        time=np.arange(steps) * 0.2,
        q=rng.normal(size=(steps, joints)),
        dq=rng.normal(size=(steps, joints)),
        tau_commanded=rng.normal(size=(steps, joints)),
        hand_width=np.full(steps, 0.08),
    )


def test_joint_state_and_commands_round_trip_and_leave_the_record_unchanged(tmp_path):
    episode = with_proprioception(make_episode())
    save_robot_episode(tmp_path / "episode.npz", episode)
    loaded = load_robot_episode(tmp_path / "episode.npz")
    for name in ("time", "q", "dq", "tau_commanded", "hand_width"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(episode, name))
    np.testing.assert_array_equal(
        extract_robot_record(loaded).waypoints, extract_robot_record(make_episode()).waypoints
    )


def push_episode(touch: int | None, k: int = 8) -> RobotEpisode:
    """make_episode as a push: the hand closes on nothing at step k (opening 0) and an external
    torque says it touches the object from step `touch` on (None: never), over an estimate that
    reads 0.6 Nm on joint 2 in free space."""
    episode = with_proprioception(make_episode(k=k))
    hand_width = np.where(np.arange(episode.steps) >= k, 0.0, 0.08)
    tau_external = np.zeros((episode.steps, 7))
    tau_external[:, 1] = 0.6
    if touch is not None:
        tau_external[touch:, 3] = -0.4  # Nm on the elbow, either sign: a light drawer pushed in
    return dataclasses.replace(episode, hand_width=hand_width, tau_external=tau_external)


def test_a_push_contact_is_where_the_closed_hand_first_touches():
    episode = push_episode(touch=11)
    record = extract_robot_record(episode)
    assert record.provenance["contact_step"] == 11
    assert record.provenance["trajectory_steps"][0] == 11
    np.testing.assert_allclose(record.waypoints[0], expected_pixels(episode, [11])[0], atol=1e-6)


def test_a_grasp_keeps_the_closing_step_whatever_the_torques():
    episode = push_episode(touch=11)
    grasp = dataclasses.replace(episode, hand_width=np.where(np.arange(24) >= 8, 0.02, 0.08))
    assert extract_robot_record(grasp).provenance["contact_step"] == 8
    # Without the external torques there is no telling: the closing step.
    assert (
        extract_robot_record(dataclasses.replace(episode, tau_external=None)).provenance["contact_step"] == 8
    )


def moving_object_mask(moved: int, steps: int = 24) -> np.ndarray:
    """Per-frame object masks: the object is pushed 2 px along +u from step `moved` on."""
    masks = np.repeat(object_mask()[None], steps, axis=0)
    masks[moved:] = np.roll(object_mask(), 2, axis=1)
    return masks


def test_a_push_touches_where_the_object_starts_to_move_when_the_torque_sample_misses_it():
    # A light door knocked by the fingertips: the torque samples read nothing, the door moves at 10.
    episode = dataclasses.replace(push_episode(touch=None), object_mask=moving_object_mask(10))
    assert extract_robot_record(episode).provenance["contact_step"] == 10
    # The earlier of the two signals wins.
    both = dataclasses.replace(push_episode(touch=12), object_mask=moving_object_mask(10))
    assert extract_robot_record(both).provenance["contact_step"] == 10
    # The robot passing over the object is not the object moving.
    robot = np.zeros((24, HEIGHT, WIDTH), dtype=bool)
    robot[9:13, :, 28:] = True  # over the object's right part, where it changes, at steps 9-12
    hidden = dataclasses.replace(episode, robot_mask=robot)
    assert extract_robot_record(hidden).provenance["contact_step"] == 13


def test_a_push_that_never_touches_is_rejected():
    with pytest.raises(SourceDataError, match="never touched the object"):
        extract_robot_record(push_episode(touch=None))


def test_external_torques_round_trip(tmp_path):
    episode = push_episode(touch=11)
    save_robot_episode(tmp_path / "episode.npz", episode)
    np.testing.assert_array_equal(
        load_robot_episode(tmp_path / "episode.npz").tau_external, episode.tau_external
    )


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"q": np.zeros((24,))}, r"q must have shape \(T, N\) = \(24, joints\)"),
        ({"dq": np.zeros((24, 6))}, r"dq must have shape \(24, 7\)"),
        ({"tau_commanded": np.zeros((23, 7))}, r"tau_commanded must have shape \(24, 7\)"),
        ({"hand_width": np.zeros(3)}, r"hand_width must have shape \(24,\)"),
        ({"time": np.zeros(24)}, "time must increase strictly"),
        ({"q": np.full((24, 7), np.nan)}, "q contains NaN or inf"),
        ({"tau_external": np.zeros((24, 6))}, r"tau_external must have shape \(24, 7\)"),
        ({"q": None}, "dq, tau_commanded and tau_external need q"),
    ],
)
def test_bad_joint_state_is_rejected_with_a_reason(change, reason):
    episode = with_proprioception(make_episode())
    with pytest.raises(SourceDataError, match=reason):
        dataclasses.replace(episode, **change)


def behind_camera(episode: RobotEpisode) -> dict:
    p_WE = episode.p_WE.copy()
    p_C = transform_points(invert_pose(episode.X_WC), p_WE)
    p_C[8:, 2] *= -1.0
    return {"p_WE": transform_points(episode.X_WC, p_C)}


def off_image(episode: RobotEpisode) -> dict:
    p_WE = episode.p_WE.copy()
    p_WE[8:] += episode.X_WC[:3, 0] * 2.0  # 2 m along the camera's +x: far right of the image
    return {"p_WE": p_WE}


def with_nan(episode: RobotEpisode) -> dict:
    p_WE = episode.p_WE.copy()
    p_WE[5, 1] = np.nan
    return {"p_WE": p_WE}


def scaled_camera(episode: RobotEpisode) -> dict:
    X_WC = episode.X_WC.copy()
    X_WC[:3, :3] *= 1.1
    return {"X_WC": X_WC}


def frozen_after_grasp(episode: RobotEpisode) -> dict:
    p_WE = episode.p_WE.copy()
    p_WE[8:] = p_WE[8]
    return {"p_WE": p_WE}


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda e: {"gripper": np.zeros(24)}, "never closes"),
        (lambda e: {"gripper": np.ones(24)}, "closed throughout"),
        (behind_camera, "behind camera"),
        (off_image, "outside the 64x48 image"),
        (lambda e: {"object_mask": np.zeros((HEIGHT, WIDTH), bool)}, "mask is empty"),
        (with_nan, r"NaN .* at steps \[5\]"),
        (scaled_camera, "not a rigid transform"),
        (frozen_after_grasp, "does not move after the gripper closes at step 8"),
    ],
)
def test_bad_robot_episodes_are_rejected_with_a_reason(change, reason):
    episode = make_episode()
    with pytest.raises(SourceDataError, match=reason):
        extract_robot_record(dataclasses.replace(episode, **change(episode)))


def test_malformed_robot_episode_files_are_rejected(tmp_path):
    with pytest.raises(SourceDataError, match=r"object_mask must have shape \(48, 64\) or \(24, 48, 64\)"):
        make_episode(object_mask=np.ones((5, 5), bool))
    arrays = {"rgb": np.zeros((2, 4, 4, 3), np.uint8), "K": np.eye(3)}
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(SourceDataError, match=r"partial.npz: missing field\(s\) \['X_WC', 'p_WE'"):
        load_robot_episode(tmp_path / "partial.npz")
    (tmp_path / "garbage.npz").write_bytes(b"no zip here")
    with pytest.raises(SourceDataError, match="not a readable episode"):
        load_robot_episode(tmp_path / "garbage.npz")


@pytest.mark.parametrize("load", [load_robot_episode, load_hoi_sequence])
def test_a_npy_file_given_as_an_episode_or_sequence_is_a_source_data_error(tmp_path, load):
    with open(tmp_path / "episode.npy", "wb") as file:
        np.save(file, np.zeros((2, 3)))
    with pytest.raises(SourceDataError, match=r"episode.npy is not a readable .* \.npz .*single \.npy array"):
        load(tmp_path / "episode.npy")


def test_robot_and_hoi_reject_a_non_finite_K_alike():
    K = INTRINSICS.K.copy()
    K[0, 2] = np.inf
    with pytest.raises(SourceDataError, match="K is not a valid intrinsic matrix: K contains NaN or inf"):
        extract_robot_record(make_episode(K=K))
    with pytest.raises(SourceDataError, match="K is not a valid intrinsic matrix: K contains NaN or inf"):
        extract_hoi_record(make_sequence(K=K))


def test_extracted_waypoints_are_a_read_only_copy():
    waypoints = np.array([[40.0, 30.0], [45.0, 30.0]])
    extracted = ExtractedRecord(
        task="open the drawer",
        object_name="drawer",
        source="custom",
        waypoints=waypoints,
        image=np.zeros((HEIGHT, WIDTH, 3), np.uint8),
        mask=object_mask(),
    )
    waypoints[0] = [0.0, 0.0]
    np.testing.assert_array_equal(extracted.waypoints[0], [40.0, 30.0])
    assert not extracted.waypoints.flags.writeable


def test_ingest_adds_good_episodes_and_reports_bad_ones(tmp_path):
    save_robot_episode(tmp_path / "good.npz", make_episode())
    save_robot_episode(tmp_path / "bad.npz", make_episode(gripper=np.zeros(24)))
    store = MemoryStore.open(tmp_path / "memory", create=True)
    seen = []
    outcomes = ingest_files(
        store,
        [tmp_path / "good.npz", tmp_path / "bad.npz", tmp_path / "absent.npz"],
        lambda path: extract_robot_record(load_robot_episode(path), episode_name=path.stem),
        on_outcome=lambda i, n, outcome: seen.append((i, n, outcome.name)),
    )
    assert [outcome.added for outcome in outcomes] == [True, False, False]
    assert "never closes" in outcomes[1].reason and "does not exist" in outcomes[2].reason
    assert seen == [(1, 3, "good"), (2, 3, "bad"), (3, 3, "absent")]
    assert [record.record_id for record in store.records()] == [outcomes[0].record_id]
    assert MemoryStore.open(tmp_path / "memory").records()[0].provenance["episode"] == "good"


# --------------------------------------------------------------------------------------------------
# HOI


def make_sequence(frames: int = 6, **changes) -> HoiSequence:
    """A hand moving +4 px in u per frame; its keypoints straddle the object's left edge (u = 30)."""
    masks = np.repeat(object_mask()[None], frames, axis=0)
    keypoints = np.full((frames, 21, 2), np.nan)
    for t in range(frames):
        # 7 keypoints on the object (u = 32 + 4t .. 38 + 4t, v = 30), 7 left of it, 7 undetected (NaN).
        keypoints[t, :7] = np.stack([32.0 + 4 * t + np.arange(7), np.full(7, 30.0)], axis=1)
        keypoints[t, 7:14] = np.stack([np.full(7, 5.0), np.arange(7) + 10.0], axis=1)
    rgb = np.zeros((frames, HEIGHT, WIDTH, 3), np.uint8)
    rgb[:, :, :, 1] = np.arange(frames, dtype=np.uint8)[:, None, None]
    sequence = HoiSequence(
        rgb=rgb,
        hand_keypoints=keypoints,
        object_masks=masks,
        segment=(1, 5),
        task="open the drawer",
        K=INTRINSICS.K,
    )
    return dataclasses.replace(sequence, **changes)


def test_hoi_waypoints_average_only_the_keypoints_on_the_object():
    record = extract_hoi_record(make_sequence(), sequence_name="ZY2021/drawer/s1")
    # Frames 1..4: mean of u = 32 + 4t .. 38 + 4t is 35 + 4t, v = 30; contact already on the object.
    np.testing.assert_allclose(record.waypoints, [[39.0, 30.0], [43.0, 30.0], [47.0, 30.0], [51.0, 30.0]])
    assert record.provenance["waypoint_frames"] == [1, 2, 3, 4]
    assert record.provenance["contact_shift_px"] == [0.0, 0.0]
    assert np.all(record.image[:, :, 1] == 1)  # I_S is the segment's start frame
    assert record.object_name == "drawer" and record.source == "hoi"
    assert record.camera.intrinsics == INTRINSICS and record.camera.X_WC is None


def test_hoi_trajectory_is_shifted_so_the_contact_is_on_the_start_frame_object():
    masks = np.repeat(object_mask()[None], 6, axis=0)
    masks[0:2] = False
    masks[0:2, 20:40, 44:56] = True  # in frames 0-1 the object starts at u = 44 (e.g. it moved)
    sequence = make_sequence(object_masks=masks)
    record = extract_hoi_record(sequence)
    # Frame 1's keypoints (u = 36 .. 42) miss its mask: frame 1 is skipped. Frames 2-4 give u means
    # 43, 47, 51; the contact (43, 30) is off the start frame's mask and moves to its nearest mask
    # pixel (44, 30), shifting every waypoint by (+1, 0).
    np.testing.assert_allclose(record.waypoints, [[44.0, 30.0], [48.0, 30.0], [52.0, 30.0]])
    assert record.provenance["waypoint_frames"] == [2, 3, 4]
    assert record.provenance["contact_shift_px"] == [1.0, 0.0]


def test_hoi_segment_with_fewer_than_two_usable_frames_is_rejected():
    keypoints = make_sequence().hand_keypoints.copy()
    keypoints[2:, :7] = np.nan  # only frame 1 keeps keypoints on the object
    with pytest.raises(SourceDataError, match=r"only 1 frame\(s\) of segment \[1, 5\)"):
        extract_hoi_record(make_sequence(hand_keypoints=keypoints))


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"segment": (4, 9)}, r"segment \[4, 9\) is not a non-empty range"),
        ({"hand_keypoints": np.zeros((6, 5, 2))}, r"hand_keypoints must be \(6, 21, 2\)"),
        ({"object_masks": np.zeros((6, HEIGHT, WIDTH), bool)}, "start frame 1 is empty"),
    ],
)
def test_bad_hoi_sequences_are_rejected(changes, reason):
    with pytest.raises(SourceDataError, match=reason):
        extract_hoi_record(make_sequence(**changes))


def test_hoi_sequence_round_trips_through_its_file_format(tmp_path):
    save_hoi_sequence(tmp_path / "seq.npz", make_sequence())
    loaded = load_hoi_sequence(tmp_path / "seq.npz")
    assert loaded.segment == (1, 5) and loaded.task == "open the drawer"
    np.testing.assert_allclose(
        extract_hoi_record(loaded).waypoints, extract_hoi_record(make_sequence()).waypoints
    )


# --------------------------------------------------------------------------------------------------
# Custom


def test_custom_waypoints_are_interpolated_between_the_clicks():
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    record = extract_custom_record(image, "open the drawer", "drawer", start=(10, 20), end=(19, 2))
    assert record.waypoints.shape == (10, 2)
    np.testing.assert_allclose(record.waypoints[:, 0], np.arange(10, 20))
    np.testing.assert_allclose(record.waypoints[:, 1], np.arange(20, 0, -2))
    assert record.mask.all()
    assert record.provenance["mask"] == "whole image (no object mask given)"
    np.testing.assert_allclose(interpolate_waypoints((0, 0), (3, 6), 4), [[0, 0], [1, 2], [2, 4], [3, 6]])


def test_custom_with_a_mask_keeps_it():
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    record = extract_custom_record(image, "open the drawer", "drawer", (35, 25), (50, 25), mask=object_mask())
    np.testing.assert_array_equal(record.mask, object_mask())
    assert record.provenance["mask"] == "given"


@pytest.mark.parametrize(
    ("start", "end", "mask", "reason"),
    [
        ((64, 10), (10, 10), None, r"start pixel \(64, 10\) lies outside the 64x48 image"),
        ((-1, 10), (10, 10), None, "start pixel .* outside"),
        ((10, 10), (10, 48), None, "end pixel .* outside"),
        ((10, 10), (10, 10), None, "same pixel"),
        ((10, 10), (40, 30), "object", r"start pixel \(10, 10\) is not on the object mask"),
        ((35, 25), (40, 30), np.ones((4, 4), bool), "mask is 4x4 but the image is 64x48"),
        ((35, 25), (40, 30), np.ones(64, bool), r"mask is of shape \(64,\) but the image is 64x48"),
    ],
)
def test_bad_custom_annotations_are_rejected(start, end, mask, reason):
    if isinstance(mask, str):
        mask = object_mask()
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    with pytest.raises(SourceDataError, match=reason):
        extract_custom_record(image, "open the drawer", "drawer", start, end, mask=mask)


# --------------------------------------------------------------------------------------------------
# Object names


@pytest.mark.parametrize(
    ("task", "name"),
    [
        ("open the drawer", "drawer"),
        ("Pick up the mug from the table.", "mug"),
        ("Open the top drawer of the desk", "top drawer"),
        ("close the microwave", "microwave"),
        ("pickup the bottle", "bottle"),
    ],
)
def test_object_name_from_task(task, name):
    assert object_name_from_task(task) == name


def test_object_name_from_a_task_without_object_is_an_error():
    with pytest.raises(RecordError, match="no object name found"):
        object_name_from_task("open up")


def test_image_files_that_cannot_be_read_are_named_with_the_reason(tmp_path, monkeypatch):
    from pathlib import Path

    with pytest.raises(SourceDataError, match="is a directory, not an image file"):
        load_rgb_image(tmp_path)
    with pytest.raises(FileNotFoundError, match="mask .*missing.png does not exist"):
        load_mask_image(tmp_path / "missing.png")
    (tmp_path / "photo.png").write_bytes(b"")

    def denied(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(SourceDataError, match="photo.png cannot be read: Permission denied"):
        load_rgb_image(tmp_path / "photo.png")
