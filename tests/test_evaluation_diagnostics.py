"""Stage diagnostics against known truths: DTM, 3D distance, direction errors, the first failed stage."""

from types import SimpleNamespace

import numpy as np
import pytest

from ram_drake.evaluation.diagnostics import (
    DiagnosticsError,
    EpisodeDiagnostics,
    ExecutionDiagnostics,
    GraspDiagnostics,
    PerceivedAffordance,
    PerceptionFailure,
    SceneTruth,
    TargetPart,
    angle_deg,
    contact_distance_to_parts,
    execution_diagnostics,
    first_failed_stage,
    image_direction,
    perception_diagnostics,
    summarise_rows,
    summary_row,
)
from ram_drake.evaluation.perception_harness import format_perception_table, summarise_perception
from ram_drake.geometry import CameraIntrinsics, ImageCrop, project_points
from tests.doubles.diagnostics import executed, perceived_stages

CAMERA = CameraIntrinsics(200, 200, 100.0, 100.0, 99.5, 99.5)
X_WC = np.eye(4)  # camera at the origin looking along +z: world = camera frame


def pose(x, y, z):
    X = np.eye(4)
    X[:3, 3] = [x, y, z]
    return X


def drawer_handle(x=0.0, y=0.0, z=1.0, sign=1.0, name="drawer"):
    """A 10 x 2 x 2 cm handle 1 m ahead, pulled towards the camera (-z) when opened."""
    return TargetPart(
        name, pose(x, y, z), (0.10, 0.02, 0.02), "prismatic", np.array([0, 0, -1.0]), np.zeros(3), sign
    )


def test_a_point_in_the_box_is_at_distance_zero_and_one_outside_at_its_gap():
    part = drawer_handle()
    assert part.distance(np.array([0.01, 0.0, 1.0])) == 0.0
    assert part.distance(np.array([0.15, 0.0, 1.0])) == pytest.approx(0.10)  # 0.15 - half of 0.10
    assert np.allclose(part.nearest_point(np.array([0.0, 0.5, 1.0])), [0.0, 0.01, 1.0])


def test_true_motion_follows_the_joint_and_the_task_sense():
    assert np.allclose(drawer_handle().motion_at(np.zeros(3)), [0, 0, -1])
    assert np.allclose(drawer_handle(sign=-1.0).motion_at(np.zeros(3)), [0, 0, 1])
    # A door hinged about +y through x = -0.3: its handle at x = 0 swings towards -z when opened.
    door = TargetPart(
        "door", pose(0, 0, 1.0), (0.02, 0.1, 0.02), "revolute", np.array([0, 1.0, 0]), [-0.3, 0, 1.0]
    )
    assert np.allclose(door.motion_at(np.array([0.0, 0, 1.0])), [0, 0, -1])
    mug = TargetPart("mug", pose(0, 0, 1.0), (0.02, 0.02, 0.02), "lift", np.array([0, 0, 1.0]), np.zeros(3))
    assert np.allclose(mug.motion_at(np.ones(3)), [0, 0, 1])
    with pytest.raises(DiagnosticsError, match="motion"):
        TargetPart("x", pose(0, 0, 1), (1, 1, 1), "twist", np.zeros(3), np.zeros(3))


def test_dtm_is_zero_on_the_part_and_the_pixel_gap_off_it_for_the_nearest_part():
    parts = [drawer_handle(x=0.3, name="other"), drawer_handle()]
    (on_uv,) = project_points(CAMERA, np.array([[0.0, 0.0, 0.99]]))
    assert contact_distance_to_parts(on_uv, parts, CAMERA, X_WC, None) == (0.0, 1)
    # 11 px below the handle's centre: the handle (2 cm at 1 m, 2 px tall) ends 1 px below its centre.
    dtm, index = contact_distance_to_parts(on_uv + [0.0, 11.0], parts, CAMERA, X_WC, None)
    assert index == 1 and dtm == pytest.approx(10.0, abs=1.0)


def scene_truth(parts):
    depth = np.full((200, 200), 1.2, dtype=np.float32)  # a wall behind the handle
    return SceneTruth("open the drawer", "drawer", "open", tuple(parts), CAMERA, X_WC, depth)


def perceived(contact_C, direction_C, direction_uv, task="open the drawer", obj="drawer"):
    (contact_uv,) = project_points(CAMERA, contact_C[None])
    crop = ImageCrop(0, 0, 200, 200, 200, 200)  # the whole image: crop pixels = image pixels
    return PerceivedAffordance(
        "r0", task, obj, contact_uv, np.asarray(direction_uv, float), contact_uv[None], np.ones(1, bool),
        np.asarray(contact_C, float), np.asarray(direction_C, float), crop,
    )  # fmt: skip


def test_perception_diagnostics_measure_a_known_contact_and_direction():
    truth = scene_truth([drawer_handle(0.2, 0.1)])
    on_handle = np.array([0.2, 0.1, 0.99])
    true_uv = image_direction(CAMERA, X_WC, on_handle, np.array([0, 0, -1.0]))  # out from the centre
    assert true_uv @ [2.0, 1.0] / np.sqrt(5) == pytest.approx(1.0)
    # On the handle, tau3D 45 deg off the pull (towards the camera and left), tau2D on its image.
    tilted = np.array([-np.sin(np.pi / 4), 0.0, -np.cos(np.pi / 4)])
    result = perception_diagnostics(perceived(on_handle, tilted, true_uv), truth)
    assert result.retrieval.task_match and result.retrieval.object_match
    assert result.transfer.dtm_crop_px == 0.0 and result.transfer.contact_on_part
    assert result.transfer.direction_2d_error_deg == pytest.approx(0.0, abs=1e-6)
    assert result.lifting.contact_to_part_m == 0.0
    assert result.lifting.direction_error_deg == pytest.approx(45.0)
    assert not result.lifting.direction_right
    # 9 cm below the handle, pulled right on, tau2D turned 90 deg: the contact is off, tau3D right.
    below = np.array([0.2, 0.2, 0.99])
    off = perception_diagnostics(perceived(below, [0, 0, -1.0], [-true_uv[1], true_uv[0]]), truth)
    assert off.lifting.contact_to_part_m == pytest.approx(0.09)
    assert off.lifting.direction_error_deg == pytest.approx(0.0, abs=1e-6)
    assert not off.transfer.contact_on_part and off.transfer.dtm_crop_px > 5.0
    assert off.transfer.direction_2d_error_deg == pytest.approx(90.0, abs=3.0)
    assert not off.transfer.direction_2d_right


def test_a_motion_along_the_cameras_ray_has_no_image_direction_to_miss():
    truth = scene_truth([drawer_handle()])  # straight ahead, pulled straight at the camera
    result = perception_diagnostics(perceived(np.array([0.0, 0.0, 0.99]), [0, 0, -1.0], [1.0, 0]), truth)
    assert result.transfer.direction_2d_error_deg is None and result.transfer.direction_2d_right
    assert result.lifting.direction_error_deg == pytest.approx(0.0, abs=1e-6)


def test_the_nearest_acceptable_part_is_the_one_diagnosed():
    truth = scene_truth([drawer_handle(y=-0.2, name="top"), drawer_handle(y=0.2, name="bottom")])
    result = perception_diagnostics(perceived(np.array([0.0, 0.2, 0.99]), [0, 0, -1.0], [0, 1.0]), truth)
    assert result.transfer.dtm_crop_px == 0.0
    assert result.transfer.part == "bottom" and result.lifting.contact_to_part_m == 0.0


def test_angles_and_image_directions():
    assert angle_deg([1, 0], [0, 1]) == pytest.approx(90.0)
    assert angle_deg([1, 0, 0], [-1, 0, 0]) == pytest.approx(180.0)
    # +x in the world (camera) frame images as +u anywhere in front of the camera.
    assert np.allclose(image_direction(CAMERA, X_WC, np.array([0.2, 0.1, 1.0]), [1.0, 0, 0]), [1, 0])


def test_the_first_wrong_stage_is_named_in_pipeline_order():
    assert first_failed_stage(True, perceived_stages(task_match=False), executed()) is None
    assert (
        first_failed_stage(False, perceived_stages(task_match=False, dtm_ok=False), executed()) == "retrieval"
    )
    # The 2D contact off the part but c3D on it; the direction right in 2D, wrong in 3D.
    assert first_failed_stage(False, perceived_stages(dtm_ok=False, dir3d_ok=False), executed()) == "lifting"
    assert (
        first_failed_stage(False, perceived_stages(dir2d_ok=False, dir3d_ok=False), executed()) == "transfer"
    )
    assert first_failed_stage(False, perceived_stages(dtm_ok=False, c3d_ok=False), executed()) == "transfer"
    # A 2D error lifting repaired is not where the episode went wrong.
    assert first_failed_stage(False, perceived_stages(dir2d_ok=False), executed()) == "motion"
    assert first_failed_stage(False, perceived_stages(dtm_ok=False), executed(found=False)) == "grasp"
    # Without lifting (no depth) transfer is judged in 2D.
    unlifted = perceived_stages(dir2d_ok=False, lifted=False)
    assert first_failed_stage(False, unlifted, executed()) == "transfer"
    assert first_failed_stage(False, perceived_stages(dir3d_ok=False), executed(found=False)) == "lifting"
    assert first_failed_stage(False, perceived_stages(), executed(found=False)) == "grasp"
    assert first_failed_stage(False, perceived_stages(), executed(on_part=False)) == "grasp"
    assert (
        first_failed_stage(False, perceived_stages(), executed(phase="failed", post_contact=False)) == "grasp"
    )
    assert first_failed_stage(False, perceived_stages(), executed()) == "motion"
    assert (
        first_failed_stage(False, PerceptionFailure("perception: DepthError"), executed(found=False))
        == "perception"
    )
    assert first_failed_stage(False, None, executed(found=False)) == "grasp"  # an oracle episode


def test_execution_diagnostics_measure_the_grasp_against_contact_and_part():
    X_WG = pose(0.0, 0.03, 1.0)  # 3 cm below the handle's centre, 2 cm below the handle
    plan = SimpleNamespace(X_WG_grasp=X_WG, candidate=SimpleNamespace(kind="antipodal"), candidates_tried=2)
    status = SimpleNamespace(
        plan=plan,
        affordance=SimpleNamespace(p_WC=np.array([0.0, 0.0, 1.0])),
        reason="",
        phase=SimpleNamespace(value="done"),
        history=((0.0, "plan"), (1.0, "post_contact"), (2.0, "done")),
        details={"post_contact_travel_m": 0.2, "approach_torque_nm": 14.5},
    )
    result = execution_diagnostics(status, [drawer_handle()], True, 0.2)
    assert result.grasp.distance_to_contact_m == pytest.approx(0.03)
    assert result.grasp.distance_to_part_m == pytest.approx(0.02) and result.grasp.on_part
    assert result.motion.reached_post_contact and result.motion.success
    assert result.motion.approach_torque_nm == 14.5
    failed = SimpleNamespace(
        plan=None,
        affordance=status.affordance,
        reason="GraspPlanningError: none of the 20 grasps tried ... is reachable",
        phase=SimpleNamespace(value="failed"),
        history=((0.0, "plan"), (0.1, "failed")),
        details={},
    )
    result = execution_diagnostics(failed, [drawer_handle()], False)
    assert result.grasp.to_dict() == {"found": False, "ik": False, "reason": failed.reason}
    assert result.motion.approach_torque_nm is None  # no plan: the arm never moved to a grasp
    push = SimpleNamespace(X_WG_grasp=X_WG, candidate=None, candidates_tried=0, contact="push")
    result = execution_diagnostics(SimpleNamespace(**{**vars(status), "plan": push}), [drawer_handle()], True)
    assert result.grasp.kind == "push"  # a push plan has no grasp candidate


def test_the_json_form_keeps_only_the_figures_a_stage_has():
    """to_dict is what result.json and the benchmark's rows hold: a stage's figures that do not
    apply (no lifting without depth, no distances without a grasp) are left out, not null."""
    unlifted = perceived_stages(lifted=False)
    failed = ExecutionDiagnostics(GraspDiagnostics(False, None, reason="no candidate"), executed().motion)
    data = EpisodeDiagnostics(unlifted, failed, "grasp").to_dict()
    assert data["perception"]["lifting"] == {"part": "handle"}
    assert data["execution"]["grasp"] == {"found": False, "ik": None, "reason": "no candidate"}
    assert set(data["perception"]) == {"retrieval", "transfer", "lifting"} and data["failed_stage"] == "grasp"
    lifted = EpisodeDiagnostics(perceived_stages(), executed(), None).to_dict()["perception"]["lifting"]
    assert lifted["true_direction_world"] == [0, 0, 1] and lifted["direction_right"] is True
    assert EpisodeDiagnostics(PerceptionFailure("perception: DepthError"), failed, "perception").to_dict()[
        "perception"
    ] == {"error": "perception: DepthError"}
    row = summary_row(EpisodeDiagnostics(PerceptionFailure("perception: DepthError"), failed, "perception"))
    assert row["perception_error"] == "perception: DepthError" and row["dtm_crop_px"] is None
    assert row["grasp_found"] is False and row["failed_stage"] == "perception"


def test_summaries_give_per_task_medians_and_rates():
    rows = [
        {"task": "a", "dtm_crop_px": 0.0, "direction_error_deg": 10.0, "failed_stage": None},
        {"task": "a", "dtm_crop_px": 20.0, "direction_error_deg": 50.0, "failed_stage": "transfer"},
        {"task": "a", "dtm_crop_px": 4.0, "direction_error_deg": 20.0, "failed_stage": "transfer"},
    ]
    summary = summarise_rows(rows)["a"]
    assert summary["median_dtm_crop_px"] == 4.0 and summary["median_direction_error_deg"] == 20.0
    assert summary["contact_on_part_rate"] == pytest.approx(200 / 3)
    assert summary["failed_stages"] == {"transfer": 2}


def test_the_harness_summary_counts_a_perception_error_as_wrong():
    ok = {
        "task": "a", "retrieval_ok": True, "dtm_crop_px": 0.0, "contact_to_part_m": 0.0,
        "direction_2d_error_deg": 5.0, "direction_error_deg": 5.0, "wall_ms": 700.0,
    }  # fmt: skip
    summary = summarise_perception([ok, {"task": "a", "error": "DepthError: no depth"}])
    figures = summary["tasks"]["a"]
    assert figures["episodes"] == 2 and figures["errors"] == 1
    assert figures["contact_on_part_rate"] == 50.0 and figures["direction_right_rate"] == 50.0
    assert figures["median_dtm_crop_px"] == 0.0
    assert summary["average"]["contact_on_part_rate"] == 50.0
    assert "average" in format_perception_table(summary)


def test_diagnose_arguments_parse_seed_ranges_and_stage_fields():
    from ram_drake.evaluation.diagnose_commands import parse_seeds, stage_config

    assert parse_seeds("5-9") == [5, 6, 7, 8, 9] and parse_seeds("1,3") == [1, 3]
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds("five")
    assert stage_config("transfer", ["refine_radius_px=0"]).refine_radius_px == 0
    with pytest.raises(ValueError, match="unknown field"):
        stage_config("lifting", ["no_such_field=1"])


def test_every_drawer_of_a_chest_is_an_acceptable_part_for_open_the_drawer():
    from ram_drake.evaluation.diagnostics import episode_parts
    from ram_drake.evaluation.episode import prepare_task_episode
    from ram_drake.tasks.registry import get_task

    task = get_task("open the drawer")
    seed = next(s for s in range(20) if task.make_episode(s).target.alternatives)
    run = prepare_task_episode("open the drawer", seed=seed)
    parts = episode_parts(run.episode, run.plant, run.plant.GetMyContextFromRoot(run.context))
    assert len(parts) == run.episode.target.description.parameters["num_drawers"]
    assert len({part.name for part in parts}) == len(parts)
    heights = sorted(part.X_WP[2, 3] for part in parts)
    assert np.all(np.diff(heights) > 0.05)  # one handle per drawer, stacked
    for part in parts:  # each drawer slides out towards the robot
        assert part.motion == "prismatic" and part.axis_W @ run.episode.target.joint_axis_W > 0.999


@pytest.mark.parametrize("task", ["close the cabinet", "close the drawer"])
def test_a_close_task_part_is_the_whole_pushed_body(task):
    from ram_drake.evaluation.diagnostics import episode_parts
    from ram_drake.evaluation.episode import prepare_task_episode

    run = prepare_task_episode(task, seed=0)
    context = run.plant.GetMyContextFromRoot(run.context)
    (part,) = episode_parts(run.episode, run.plant, context)
    handle = run.episode.target.handle
    assert sorted(part.size)[1] > 2.5 * sorted(handle.size)[1]  # a door or drawer front, not a handle
    p_handle = run.episode.handle_pose(run.plant, context)[:3, 3]
    assert part.distance(p_handle) < 1e-9  # the handle is on the pushed body
    assert part.motion in ("prismatic", "revolute") and part.sign == -1.0
