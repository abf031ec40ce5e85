"""The grasp planner tolerates a near miss (a contact a few cm off a handle still grasps the handle)
and prefers grasps that leave the arm room to move along the affordance."""

from pathlib import Path

import numpy as np
import pytest

from ram_drake import panda
from ram_drake.control.clearance import arm_meets
from ram_drake.control.grasp_planner import (
    GraspPlannerConfig,
    GraspPlanningError,
    WorldAffordance,
    joint_limit_room,
    path_room,
    plan_grasp,
)
from ram_drake.control.ik import IKSettings, tcp_pose
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant
from tests.test_grasp_sampling import single_view_handle

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
# The handle scene (a bar along x in front of a wall facing -y) turned to face the robot: its x
# becomes the world's y, its -y the world's -x; the bar's centre line sits at (0.6, 0, 0.3).
R_WS = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
p_WS = np.array([0.6, 0.0, 0.3])
VIEWPOINT_W = np.array([0.1, 0.0, 0.6])


@pytest.fixture(scope="module")
def plant():
    return MakeArmControllerPlant(load_scenario(DEFAULT_FILE))


def handle_cloud_W() -> np.ndarray:
    """The single-view handle scene in the world frame (the bar at p_WS, facing the robot)."""
    cloud, _ = single_view_handle()
    return cloud @ R_WS.T + p_WS


@pytest.fixture(scope="module")
def cloud_W():
    return handle_cloud_W()


def test_a_contact_on_the_front_below_the_handle_grasps_the_handle(plant, cloud_W):
    # 8 cm below the bar, on the wall: nothing there can be grasped.
    contact = WorldAffordance(np.array([0.645, 0.0, 0.22]), np.array([-1.0, 0.0, 0.0]))
    any_room = GraspPlannerConfig(min_path_room=0.0)  # the first reachable grasp, aligned ones first
    plan = plan_grasp(plant, cloud_W, contact, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(0), any_room)
    p_WG = plan.X_WG_grasp[:3, 3]
    assert np.hypot(p_WG[0] - 0.6, p_WG[2] - 0.3) < 0.015  # on the bar's centre line
    assert plan.candidate.distance_to_contact == pytest.approx(np.linalg.norm(p_WG - contact.p_WC))
    assert plan.X_WG_grasp[:3, 2] @ [1.0, 0.0, 0.0] > 0.8  # approached from the front, against the pull
    near_only = GraspPlannerConfig(max_contact_distance=0.05)
    with pytest.raises(
        GraspPlanningError, match=r"no grasp candidate within 0\.05 m of .* no enclosing grasp survived"
    ):
        plan_grasp(plant, cloud_W, contact, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(0), near_only)


def test_the_closest_graspable_part_wins(plant, cloud_W):
    on_bar = WorldAffordance(np.array([0.59, 0.05, 0.3]), np.array([-1.0, 0.0, 0.0]))
    any_room = GraspPlannerConfig(min_path_room=0.0)
    plan = plan_grasp(plant, cloud_W, on_bar, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(1), any_room)
    assert plan.candidate.distance_to_contact < 0.02
    assert plan.X_WG_grasp[1, 3] == pytest.approx(0.05, abs=0.01)  # at the contact, not the bar's middle


def test_path_room_is_the_least_room_along_the_motion_and_none_beyond_reach(plant):
    q = panda.Q_HOME.copy()
    q[4] = panda.Q_MAX[4] - 0.1  # joint 5 near its limit
    X_WG = tcp_pose(plant, q)
    assert path_room(plant, X_WG, q, np.array([0.0, 0.0, 1.0]), (), IKSettings()) == pytest.approx(
        joint_limit_room(q)
    )
    along = path_room(plant, X_WG, q, np.array([0.0, 0.0, 1.0]), (0.05, 0.1), IKSettings())
    assert 0.0 < along <= joint_limit_room(q)
    assert path_room(plant, X_WG, q, np.array([1.0, 0.0, 0.0]), (1.5,), IKSettings()) == 0.0


def test_a_grasp_without_room_to_pull_gives_way_to_one_with_room(plant, cloud_W):
    on_bar = WorldAffordance(np.array([0.59, 0.0, 0.3]), np.array([-1.0, 0.0, 0.0]))

    def planned(min_path_room):
        config = GraspPlannerConfig(min_path_room=min_path_room)
        plan = plan_grasp(plant, cloud_W, on_bar, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(0), config)
        room = path_room(
            plant, plan.X_WG_grasp, plan.q_grasp, on_bar.direction_W, config.path_distances, config.ik
        )
        return plan, room

    first, first_room = planned(0.0)  # any room will do: the first reachable grasp is taken
    # A level hand at the bar's height has a wrist joint at its limit; a grasp tilted down has room.
    roomy, roomy_room = planned(0.03)
    assert first_room < 0.01 and roomy_room >= 0.03
    assert roomy.candidates_tried > first.candidates_tried
    assert first.X_WG_grasp[2, 2] > -0.3 > roomy.X_WG_grasp[2, 2]
    # No grasp has that much: every candidate is tried, and the first reachable one is kept.
    none, _ = planned(1.0)
    assert none.candidates_tried > roomy.candidates_tried
    assert np.allclose(none.X_WG_grasp, first.X_WG_grasp)


def test_a_grasp_whose_arm_would_meet_the_cloud_gives_way_to_a_clear_one(plant, cloud_W):
    on_bar = WorldAffordance(np.array([0.59, 0.0, 0.3]), np.array([-1.0, 0.0, 0.0]))
    config = GraspPlannerConfig(min_path_room=0.0)
    first = plan_grasp(plant, cloud_W, on_bar, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(0), config)
    # Something where the first plan's forearm (link6) would be at the grasp: a 3 cm ball of points.
    starts, ends, _ = panda.arm_capsules(first.q_grasp)
    centre = 0.5 * (starts[4] + ends[4])
    ball = centre + 0.015 * np.random.default_rng(1).normal(size=(400, 3)).clip(-1, 1)
    assert arm_meets(ball, first.q_grasp, config.arm_clearance)
    cluttered = np.concatenate([cloud_W, ball])
    plan = plan_grasp(plant, cluttered, on_bar, panda.Q_HOME, VIEWPOINT_W, np.random.default_rng(0), config)
    assert not np.allclose(plan.q_grasp, first.q_grasp, atol=1e-3)
    for q in (plan.q_pregrasp, 0.5 * (plan.q_pregrasp + plan.q_grasp), plan.q_grasp):
        assert not arm_meets(ball, q, config.arm_clearance)
