"""The robot's capsules against the scene's points: at a posture, along a joint line, and the way to
a pre-grasp through a via posture when the straight line is blocked; the planners keep to it."""

import numpy as np
import pytest

from ram_drake import panda
from ram_drake.control.clearance import (
    ClearanceConfig,
    arm_meets,
    capsules_meet,
    clear_way,
    line_meets,
    robot_capsules,
)
from ram_drake.control.grasp import FINGERTIP_Z, HAND_FRONT_Z
from ram_drake.control.grasp_planner import GraspPlannerConfig, WorldAffordance, plan_grasp
from ram_drake.control.ik import tcp_pose
from ram_drake.control.push_planner import PushPlannerConfig, plan_push
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant
from tests.test_grasp_planner import DEFAULT_FILE, VIEWPOINT_W, handle_cloud_W

CONFIG = ClearanceConfig()


@pytest.fixture(scope="module")
def plant():
    return MakeArmControllerPlant(load_scenario(DEFAULT_FILE))


def ball(centre: np.ndarray, radius: float = 0.03, seed: int = 1) -> np.ndarray:
    return centre + radius * np.random.default_rng(seed).normal(size=(300, 3)).clip(-1, 1)


def hand_centre(q: np.ndarray) -> np.ndarray:
    X_BG = panda.forward_kinematics_dh(q)[-1]
    return X_BG[:3, 3] + (HAND_FRONT_Z - 0.03) * X_BG[:3, 2]


def test_the_arm_meets_points_on_its_links_only():
    starts, ends, radii = panda.arm_capsules(panda.Q_HOME)
    on_link4 = 0.5 * (starts[3] + ends[3])  # link0, link2, link3, link4, link6, link7
    p_tcp = panda.forward_kinematics_dh(panda.Q_HOME)[-1][:3, 3]
    assert arm_meets(np.array([on_link4 + [0.0, 0.0, radii[3]]]), panda.Q_HOME, 0.005)
    assert not arm_meets(np.array([on_link4 + [0.0, 0.0, radii[3] + 0.01]]), panda.Q_HOME, 0.005)
    assert not arm_meets(np.array([p_tcp, p_tcp + [0.3, 0.0, 0.0]]), panda.Q_HOME, 0.005)


def test_the_hand_is_in_the_robots_capsules_and_moves_with_the_tcp():
    for q in (panda.Q_HOME, panda.Q_HOME + [0.5, 0.3, -0.2, 0.4, 0.3, -0.3, 0.6]):
        X_BG = panda.forward_kinematics_dh(q)[-1]
        body = np.array([hand_centre(q) + 0.07 * X_BG[:3, 1]])  # out along the palm, past the wrist
        finger = np.array([X_BG[:3, 3] + 0.5 * panda.HAND_OPENING_MAX * X_BG[:3, 1]])
        ahead = np.array([X_BG[:3, 3] + (FINGERTIP_Z + 0.05) * X_BG[:3, 2]])
        assert not arm_meets(body, q, 0.0)  # the arm's links alone end at the flange
        assert capsules_meet(body, robot_capsules(q), 0.0)
        assert capsules_meet(finger, robot_capsules(q), 0.0)
        assert not capsules_meet(ahead, robot_capsules(q), 0.02)


ON_BAR = WorldAffordance(np.array([0.59, 0.0, 0.3]), np.array([-1.0, 0.0, 0.0]))
PLANNER = GraspPlannerConfig(min_path_room=0.0)


@pytest.fixture(scope="module")
def handle(plant):
    """The handle scene of the grasp planner's tests, and the plan there without anything else."""
    cloud_W = handle_cloud_W()
    rng = np.random.default_rng(0)
    return cloud_W, plan_grasp(
        plant,
        cloud_W,
        ON_BAR,
        panda.Q_HOME,
        VIEWPOINT_W,
        rng,
        PLANNER,
    )


def clear_legs(scene: np.ndarray, q_from: np.ndarray, plan, config: ClearanceConfig) -> bool:
    legs = [q_from] + ([] if plan.q_via is None else [plan.q_via]) + [plan.q_pregrasp]
    return not any(line_meets(scene, a, b, config) for a, b in zip(legs, legs[1:], strict=False))


def test_a_blocked_straight_way_goes_through_a_via_posture_whose_legs_are_clear(plant, handle):
    _, first = handle
    q_pre, X_WG_pre = first.q_pregrasp, first.X_WG_pregrasp
    assert first.q_via is None
    scene = ball(hand_centre(0.5 * (panda.Q_HOME + q_pre)))  # where the hand is halfway
    assert line_meets(scene, panda.Q_HOME, q_pre, CONFIG)
    assert not capsules_meet(scene, robot_capsules(q_pre), CONFIG.clearance)
    clear, q_via = clear_way(plant, scene, panda.Q_HOME, q_pre, X_WG_pre, CONFIG)
    assert clear and q_via is not None
    backed_off = X_WG_pre[:3, 3] - X_WG_pre[:3, 2] * np.array(CONFIG.via_distances)[:, None]
    assert np.min(np.linalg.norm(backed_off - tcp_pose(plant, q_via)[:3, 3], axis=1)) < 5e-3
    assert not line_meets(scene, panda.Q_HOME, q_via, CONFIG)
    assert not line_meets(scene, q_via, q_pre, CONFIG)
    # Nothing in the way: straight there; the arm's start walled in: no way.
    assert clear_way(plant, np.zeros((0, 3)), panda.Q_HOME, q_pre, X_WG_pre, CONFIG) == (True, None)
    start = ball(hand_centre(panda.Q_HOME))
    assert clear_way(plant, start, panda.Q_HOME, q_pre, X_WG_pre, CONFIG) == (False, None)


def test_the_grasp_planner_keeps_the_way_to_its_pregrasp_clear(plant, handle):
    cloud_W, first = handle
    scene = ball(hand_centre(0.5 * (panda.Q_HOME + first.q_pregrasp)))
    cluttered = np.concatenate([cloud_W, scene])
    rng = np.random.default_rng(0)
    plan = plan_grasp(plant, cluttered, ON_BAR, panda.Q_HOME, VIEWPOINT_W, rng, PLANNER)
    assert not clear_legs(scene, panda.Q_HOME, first, PLANNER.way)
    assert clear_legs(scene, panda.Q_HOME, plan, PLANNER.way)


def test_the_push_planner_keeps_the_way_to_its_prepush_clear_when_told_where_the_arm_waits(plant):
    push = WorldAffordance(np.array([0.6, 0.0, 0.25]), np.array([1.0, 0.0, 0.0]), contact="push")
    config = PushPlannerConfig(min_path_room=0.0)
    first = plan_push(plant, np.zeros((0, 3)), push, config)
    scene = ball(hand_centre(panda.Q_HOME + 0.7 * (first.q_pregrasp - panda.Q_HOME)))
    assert not clear_legs(scene, panda.Q_HOME, first, config.way)
    unchecked = plan_push(plant, scene, push, config)  # without q_current the way is not checked
    assert unchecked.q_via is None and np.allclose(unchecked.q_pregrasp, first.q_pregrasp)
    plan = plan_push(plant, scene, push, config, q_current=panda.Q_HOME)
    assert clear_legs(scene, panda.Q_HOME, plan, config.way)


def test_many_postures_at_once_are_each_posture_alone():
    postures = np.random.default_rng(3).uniform(panda.Q_MIN, panda.Q_MAX, size=(5, 7))
    starts, ends, radii = robot_capsules(postures)
    for k, q in enumerate(postures):
        alone = robot_capsules(q)
        assert np.allclose(starts[k], alone[0]) and np.allclose(ends[k], alone[1])
        assert np.allclose(radii, alone[2])
        assert np.allclose(panda.forward_kinematics_dh(postures)[-1][k], panda.forward_kinematics_dh(q)[-1])
