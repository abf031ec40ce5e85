"""Inverse kinematics of the Panda's TCP: reachable poses are met, unreachable ones fail clearly."""

import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from ram_drake import panda
from ram_drake.control.ik import MAX_REACH, IKError, solve_tcp_ik, tcp_pose
from ram_drake.station.panda_sim_driver import make_arm_controller_plant


@pytest.fixture(scope="module")
def plant():
    X_7H = RigidTransform(RotationMatrix.MakeZRotation(panda.HAND_YAW), [0, 0, panda.FLANGE_D])
    return make_arm_controller_plant(RigidTransform(), X_7H)


def test_reachable_poses_are_met_within_limits(plant):
    rng = np.random.default_rng(3)
    for _ in range(15):
        q_true = rng.uniform(panda.Q_MIN + 0.1, panda.Q_MAX - 0.1)
        X_target = tcp_pose(plant, q_true)
        q = solve_tcp_ik(plant, X_target, panda.Q_HOME)
        assert np.all(q >= panda.Q_MIN) and np.all(q <= panda.Q_MAX)
        X = tcp_pose(plant, q)
        assert np.linalg.norm(X[:3, 3] - X_target[:3, 3]) <= 1e-3 * np.sqrt(3) + 1e-9
        angle = (
            RotationMatrix(X[:3, :3]).InvertAndCompose(RotationMatrix(X_target[:3, :3])).ToAngleAxis().angle()
        )
        assert angle <= 0.02 + 1e-6


def test_dh_and_controller_model_agree(plant):
    q = np.array([0.3, -0.2, 0.1, -2.0, 0.2, 1.9, 0.5])
    assert tcp_pose(plant, q) == pytest.approx(panda.forward_kinematics_dh(q)[-1], abs=1e-6)


def test_pose_outside_the_workspace_fails_at_once(plant):
    X = np.eye(4)
    X[:3, 3] = [1.5, 0.0, 0.3]
    start = time.perf_counter()
    with pytest.raises(IKError, match=r"from the shoulder; the Panda reaches at most"):
        solve_tcp_ik(plant, X, panda.Q_HOME)
    assert time.perf_counter() - start < 0.5
    assert 0.85 < MAX_REACH < 1.2


def test_pose_inside_the_reach_bound_but_unreachable_fails_with_reason(plant):
    # 12 cm above the shoulder on the base axis, hand pointing down: the folded arm cannot get there.
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.0, 0.0, 0.45]
    with pytest.raises(IKError, match="no joint configuration within the limits"):
        solve_tcp_ik(plant, X, panda.Q_HOME)


def test_malformed_target_is_rejected(plant):
    with pytest.raises(IKError, match="finite 4x4"):
        solve_tcp_ik(plant, np.full((4, 4), np.nan), panda.Q_HOME)
