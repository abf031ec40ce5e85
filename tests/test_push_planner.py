"""Push plans (control/push_planner.py): the hand along the push, fingertips short of the contact,
the path checked against the scene, IK through the orientations in order."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ram_drake.control.grasp import FINGERTIP_Z
from ram_drake.control.grasp_planner import path_room
from ram_drake.control.ik import tcp_pose
from ram_drake.control.push_planner import (
    PushPlannerConfig,
    PushPlanningError,
    hand_pose,
    plan_push,
    points_in_path,
    push_points,
)
from ram_drake.messages import WorldAffordance
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant

PLANT = MakeArmControllerPlant(
    load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default")
)
PUSH = WorldAffordance(np.array([0.6, 0.0, 0.25]), np.array([1.0, 0.0, 0.0]), contact="push")


def test_the_hand_points_along_the_push_with_its_fingertips_short_of_the_contact():
    X = hand_pose(PUSH.p_WC, PUSH.direction_W, roll=0.0, standoff=0.04)
    assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3)) and np.isclose(np.linalg.det(X[:3, :3]), 1.0)
    assert np.allclose(X[:3, 2], [1.0, 0.0, 0.0])  # z_G along the push
    assert np.allclose(np.abs(X[:3, 1]), [0.0, 0.0, 1.0])  # closing axis vertical at roll 0
    fingertip = X[:3, 3] + FINGERTIP_Z * X[:3, 2]
    assert np.allclose(fingertip, PUSH.p_WC - [0.04, 0.0, 0.0])
    tilted = hand_pose(PUSH.p_WC, PUSH.direction_W, roll=np.pi / 2, standoff=0.04, pitch=np.radians(45))
    assert tilted[2, 2] < -0.7 and abs(tilted[2, 1]) < 1e-12  # pointing down, closing axis level
    assert np.isclose((tilted[:3, 3] + FINGERTIP_Z * tilted[:3, 2] - PUSH.p_WC) @ PUSH.direction_W, -0.04)


def test_points_in_the_hands_path_are_counted_those_beyond_the_fingertips_not():
    X = hand_pose(PUSH.p_WC, PUSH.direction_W, roll=0.0, standoff=0.04)
    surface = PUSH.p_WC + np.array([[0.0, dy, dz] for dy in (-0.05, 0, 0.05) for dz in (-0.05, 0, 0.05)])
    assert points_in_path(surface, X, travel=0.1) == 0  # the surface pushed lies ahead
    in_the_way = X[:3, 3] - 0.08 * X[:3, 2]  # between the pre-push and the push pose
    assert points_in_path(np.vstack([surface, in_the_way]), X, travel=0.1) == 1


def test_a_reachable_push_is_planned_level_with_its_pre_push_pose_back_along_it():
    config = PushPlannerConfig(min_path_room=0.0)  # any room will do: the first reachable orientation
    plan = plan_push(PLANT, np.zeros((0, 3)), PUSH, config)
    assert plan.contact == "push" and plan.width == 0.0 and plan.candidate is None
    assert plan.candidates_tried == 1  # the first orientation: level, closing axis vertical
    assert abs(plan.X_WG_grasp[2, 1]) > 0.99
    assert np.allclose(tcp_pose(PLANT, plan.q_grasp), plan.X_WG_grasp, atol=0.03)
    assert np.allclose(tcp_pose(PLANT, plan.q_pregrasp), plan.X_WG_pregrasp, atol=0.03)
    back = plan.X_WG_grasp[:3, 3] - plan.X_WG_pregrasp[:3, 3]
    assert np.allclose(back, config.pregrasp_distance * PUSH.direction_W)


def test_a_blocked_orientation_gives_way_to_the_next():
    first = hand_pose(PUSH.p_WC, PUSH.direction_W, 0.0, PushPlannerConfig().standoff)
    # Points above and below the fingers, where the body of a level hand with a vertical closing
    # axis passes (100 mm to either side along y_G), clear of one turned about z_G (30 mm).
    offsets = np.concatenate([np.linspace(-0.09, -0.04, 5), np.linspace(0.04, 0.09, 5)])
    post = first[:3, 3] - 0.09 * first[:3, 2] + np.outer(offsets, first[:3, 1])
    plan = plan_push(PLANT, post, PUSH, PushPlannerConfig(min_path_room=0.0))
    assert plan.candidates_tried > 2 and abs(plan.X_WG_grasp[2, 1]) < 0.9  # closing axis no longer vertical
    assert points_in_path(post, plan.X_WG_grasp, PushPlannerConfig().pregrasp_distance) == 0


def test_a_contact_too_low_to_push_moves_up_the_surface_it_lies_on():
    # A drawer front (the plane x = 0.6, z 0.01-0.12) on a table (z = 0): the transferred contact sits
    # on the front's bottom edge, where every hand pose would sweep through the table.
    grid = np.linspace(-0.15, 0.15, 31)
    front = np.array([[0.6, y, z] for y in grid for z in np.arange(0.01, 0.121, 0.005)])
    table = np.array([[x, y, 0.0] for x in np.linspace(0.3, 0.9, 61) for y in grid])
    cloud = np.concatenate([front, table])
    low = replace(PUSH, p_WC=np.array([0.59, 0.0, 0.01]))
    points = push_points(cloud, low.p_WC, PushPlannerConfig())
    assert [round(p[2], 3) for p in points] == [0.01, 0.03, 0.05, 0.07, 0.09]  # 0.11: too few points
    plan = plan_push(PLANT, cloud, low)
    assert plan.X_WG_grasp[2, 3] > 0.02  # pushed higher up the front, clear of the table
    assert points_in_path(cloud, plan.X_WG_grasp, PushPlannerConfig().pregrasp_distance) <= 5


def test_unreachable_or_grasp_affordances_are_typed_errors():
    far = replace(PUSH, p_WC=np.array([1.5, 0.0, 0.25]))
    with pytest.raises(PushPlanningError, match="unreachable"):
        plan_push(PLANT, np.zeros((0, 3)), far)
    with pytest.raises(PushPlanningError, match="needs a push affordance"):
        plan_push(PLANT, np.zeros((0, 3)), replace(PUSH, contact="grasp"))


def test_a_push_without_room_to_go_on_tries_every_orientation_and_keeps_the_roomiest():
    # 0.6 m past the contact the hand is beyond the arm's reach whatever its orientation: no
    # orientation has room, so all are tried; on a tie the earliest reachable one is kept.
    config = PushPlannerConfig(path_distances=(0.1, 0.6))
    plan = plan_push(PLANT, np.zeros((0, 3)), PUSH, config)
    assert plan.candidates_tried == len(config.orientations)
    first = plan_push(PLANT, np.zeros((0, 3)), PUSH, replace(config, min_path_room=0.0))
    assert first.candidates_tried == 1 and np.allclose(plan.X_WG_grasp, first.X_WG_grasp)


def test_a_level_push_at_a_joint_limit_gives_way_to_a_tilted_one_with_room():
    # A level hand pushing forward at table height needs joint 6 or joint 5 at the edge of its
    # range: the plan tilts the hand down instead, leaving every joint room along the push.
    config = PushPlannerConfig()
    level = plan_push(PLANT, np.zeros((0, 3)), PUSH, replace(config, min_path_room=0.0))
    plan = plan_push(PLANT, np.zeros((0, 3)), PUSH, config)
    rooms = [
        path_room(PLANT, p.X_WG_grasp, p.q_grasp, PUSH.direction_W, config.path_distances, config.ik)
        for p in (level, plan)
    ]
    assert rooms[0] < config.min_path_room <= rooms[1]
    assert plan.X_WG_grasp[2, 2] < -0.3  # pointing down
    assert np.allclose(tcp_pose(PLANT, plan.q_grasp), plan.X_WG_grasp, atol=0.03)
