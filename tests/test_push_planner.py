"""Push plans (control/push_planner.py): the hand along the push, fingertips short of the contact,
the path checked against the scene, IK through the orientations in order."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ram_drake.control.grasp import FINGERTIP_Z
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
    config = PushPlannerConfig()
    plan = plan_push(PLANT, np.zeros((0, 3)), PUSH, config)
    assert plan.contact == "push" and plan.width == 0.0 and plan.candidate is None
    assert plan.candidates_tried == 1  # the first orientation: level, closing axis vertical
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
    plan = plan_push(PLANT, post, PUSH)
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
