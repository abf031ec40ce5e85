"""Joint and Cartesian trajectories: limits hold on dense samples, limit breaches are typed errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ram_drake.control.trajectory import (
    CartesianLimits,
    JointLimitError,
    JointLimits,
    JointState,
    JointTrajectory,
    TrajectoryError,
    plan_cartesian_line,
    plan_joint_motion,
    plan_joint_waypoints,
    worst_limit_violation,
)
from ram_drake.panda import DQ_MAX, Q_HOME, Q_MAX, Q_MIN

DT = 1e-3  # s, dense sampling period


def dense_samples(trajectory):
    ts = np.arange(0.0, trajectory.duration + DT, DT)
    return (ts, *trajectory.sample_many(ts))


def test_random_reachable_goals_stay_within_all_limits():
    rng = np.random.default_rng(7)
    limits = JointLimits.panda(position_margin=0.05)
    shrink = 0.3  # rad: starts and goals this far inside, so a start's braking distance fits
    worst_jerk_ratio = 0.0
    for _ in range(200):
        q0 = rng.uniform(Q_MIN + shrink, Q_MAX - shrink)
        dq0 = rng.uniform(-0.3, 0.3, 7) * limits.dq_max
        q_goal = rng.uniform(Q_MIN + shrink, Q_MAX - shrink)
        trajectory = plan_joint_motion(JointState(q0, dq0, np.zeros(7)), q_goal, limits)
        ts, q, dq, ddq = dense_samples(trajectory)
        worst = worst_limit_violation(ts, q, dq, ddq, limits)
        assert not worst.violated, worst
        np.testing.assert_allclose(q[0], q0, atol=1e-12)
        np.testing.assert_allclose(dq[0], dq0, atol=1e-12)
        np.testing.assert_allclose(q[-1], q_goal, atol=1e-9)
        np.testing.assert_allclose(dq[-1], 0.0, atol=1e-9)
        q_low, q_high = trajectory.position_extrema()  # exact extrema bracket the dense samples
        assert np.all(q_low <= q.min(axis=0) + 1e-12) and np.all(q_high >= q.max(axis=0) - 1e-12)
        np.testing.assert_allclose(q_low, q.min(axis=0), atol=1e-5)
        np.testing.assert_allclose(q_high, q.max(axis=0), atol=1e-5)
        jerk = np.abs(np.diff(ddq, axis=0) / DT) / limits.dddq_max
        worst_jerk_ratio = max(worst_jerk_ratio, jerk.max())
    # Time-optimal: some joint uses the full jerk bound (the finite-difference check is not vacuous).
    assert worst_jerk_ratio > 0.99


def test_a_goal_outside_the_limits_names_the_joint():
    limits = JointLimits.panda()
    q_goal = Q_HOME.copy()
    q_goal[3] = Q_MAX[3] + 0.1
    with pytest.raises(JointLimitError, match=r"goal position of panda_joint4 .* upper limit -0\.0698"):
        plan_joint_motion(JointState.at_rest(Q_HOME), q_goal, limits)


def test_a_goal_inside_the_margin_band_is_rejected():
    limits = JointLimits.panda(position_margin=0.1)
    q_goal = Q_HOME.copy()
    q_goal[5] = Q_MIN[5] + 0.05
    with pytest.raises(JointLimitError, match="panda_joint6"):
        plan_joint_motion(JointState.at_rest(Q_HOME), q_goal, limits)


def test_a_start_outside_the_limits_is_rejected():
    q0 = Q_HOME.copy()
    q0[1] = Q_MIN[1] - 0.01
    with pytest.raises(JointLimitError, match="start position of panda_joint2"):
        plan_joint_motion(JointState.at_rest(q0), Q_HOME, JointLimits.panda())


def test_a_fast_start_towards_a_limit_overshoots_and_is_rejected():
    limits = JointLimits.panda()
    q0 = Q_HOME.copy()
    q0[0] = Q_MAX[0] - 0.05
    dq0 = np.zeros(7)
    dq0[0] = 1.0  # rad/s towards the upper limit: braking at 4.5 rad/s^2 needs > 0.1 rad
    with pytest.raises(JointLimitError, match=r"extremum \(high\) of panda_joint1 .* upper limit 2\.8973"):
        plan_joint_motion(JointState(q0, dq0, np.zeros(7)), Q_HOME, limits)
    # The same start moving away from the limit is fine.
    trajectory = plan_joint_motion(JointState(q0, -dq0, np.zeros(7)), Q_HOME, limits)
    assert trajectory.position_extrema()[1][0] == pytest.approx(q0[0])


def test_a_start_in_the_margin_band_may_move_away_from_its_limit():
    limits = JointLimits.panda(position_margin=0.2)
    q0 = Q_HOME.copy()
    q0[6] = Q_MAX[6] - 0.1
    trajectory = plan_joint_motion(JointState.at_rest(q0), Q_HOME, limits)
    np.testing.assert_allclose(trajectory.sample(trajectory.duration)[0], Q_HOME, atol=1e-9)


def test_position_extrema_are_exact_for_a_start_that_must_brake():
    limits = JointLimits.panda()
    dq0, ddq0 = np.zeros(7), np.zeros(7)
    dq0[0], ddq0[0] = limits.dq_max[0], 0.9 * limits.ddq_max[0]  # at the limit, still accelerating
    trajectory = plan_joint_motion(JointState(Q_HOME, dq0, ddq0), Q_HOME, limits)
    assert trajectory.segments[0].profiles[0][0].brake.duration > 0  # ruckig's brake pre-trajectory
    ts = np.arange(0.0, trajectory.duration, 1e-4)
    q, _, _ = trajectory.sample_many(ts)
    assert trajectory.position_extrema()[1][0] == pytest.approx(q[:, 0].max(), abs=1e-8)


def test_bad_inputs_raise_trajectory_errors():
    limits = JointLimits.panda()
    with pytest.raises(TrajectoryError, match="goal q must have 7 entries"):
        plan_joint_motion(JointState.at_rest(Q_HOME), Q_HOME[:6], limits)
    with pytest.raises(TrajectoryError, match="finite"):
        plan_joint_motion(JointState.at_rest(Q_HOME), np.full(7, np.nan), limits)
    fast = np.zeros(7)
    fast[4] = DQ_MAX[4]  # the hardware maximum is twice the default planning limit
    with pytest.raises(TrajectoryError, match="start velocity of panda_joint5"):
        plan_joint_motion(JointState(Q_HOME, fast, np.zeros(7)), Q_HOME, limits)
    with pytest.raises(TrajectoryError, match="velocity_scale"):
        JointLimits.panda(velocity_scale=1.5)
    with pytest.raises(TrajectoryError, match=r"q_min \+ 2 \* position_margin < q_max"):
        JointLimits.panda(position_margin=1.6)  # joint 4 spans only 3.0 rad
    with pytest.raises(TrajectoryError, match="dq_max must hold 7 finite values"):
        JointLimits(Q_MIN, Q_MAX, DQ_MAX[:6], DQ_MAX, DQ_MAX)


def test_waypoints_chain_into_one_continuous_trajectory():
    limits = JointLimits.panda()
    a = Q_HOME + np.array([0.4, 0.2, -0.3, 0.3, 0.2, 0.2, -0.5])
    b = Q_HOME + np.array([-0.3, 0.1, 0.2, -0.2, -0.4, 0.4, 0.6])
    pass_velocity = 0.2 * limits.dq_max * np.sign(b - a)
    trajectory = plan_joint_waypoints(JointState.at_rest(Q_HOME), [a, b], limits, [pass_velocity, None])
    assert trajectory.num_segments == 2
    t_join = trajectory.segment_start_times[1]
    q_join, dq_join, _ = trajectory.sample(t_join)
    np.testing.assert_allclose(q_join, a, atol=1e-9)
    np.testing.assert_allclose(dq_join, pass_velocity, atol=1e-9)
    ts, q, dq, ddq = dense_samples(trajectory)
    assert not worst_limit_violation(ts, q, dq, ddq, limits).violated  # includes jerk across the join
    np.testing.assert_allclose(q[-1], b, atol=1e-9)
    # sample and sample_many agree
    q_single = np.array([trajectory.sample(t)[0] for t in ts[::97]])
    np.testing.assert_allclose(q_single, q[::97], atol=1e-12)


def test_chaining_discontinuous_trajectories_is_refused():
    limits = JointLimits.panda()
    first = plan_joint_motion(JointState.at_rest(Q_HOME), Q_HOME + 0.1, limits)
    elsewhere = plan_joint_motion(JointState.at_rest(Q_HOME - 0.1), Q_HOME, limits)
    with pytest.raises(TrajectoryError, match="does not start where segment 0 ends"):
        JointTrajectory.chain([first, elsewhere])


def test_worst_limit_violation_finds_a_known_breach():
    limits = JointLimits.panda()
    ts = np.linspace(0.0, 0.1, 101)
    velocity = np.zeros(7)
    velocity[2] = 1.2 * limits.dq_max[2]
    q = Q_HOME + ts[:, None] * velocity
    dq = np.tile(velocity, (len(ts), 1))
    worst = worst_limit_violation(ts, q, dq, np.zeros_like(q), limits)
    assert worst.violated
    assert (worst.quantity, worst.joint_name) == ("velocity", "panda_joint3")
    assert worst.ratio == pytest.approx(1.2)
    assert worst.limit == pytest.approx(limits.dq_max[2])


def test_cartesian_line_follows_the_line_within_limits():
    limits = CartesianLimits.panda(velocity_scale=0.1)
    X_WG0 = np.eye(4)
    X_WG0[:3, :3] = Rotation.from_euler("x", np.pi).as_matrix()  # pointing down
    X_WG0[:3, 3] = [0.5, 0.0, 0.3]
    direction = np.array([1.0, 1.0, 0.0])
    R_end = Rotation.from_euler("z", 0.2).as_matrix() @ X_WG0[:3, :3]
    line = plan_cartesian_line(X_WG0, direction, 0.3, limits, R_WG_end=R_end)
    ts = np.arange(0.0, line.duration + DT, DT)
    X_WG, V_WG = line.sample_many(ts)
    u = direction / np.linalg.norm(direction)
    offsets = X_WG[:, :3, 3] - X_WG0[:3, 3]
    np.testing.assert_allclose(offsets - np.outer(offsets @ u, u), 0.0, atol=1e-12)  # on the line
    np.testing.assert_allclose(X_WG[-1, :3, 3], X_WG0[:3, 3] + 0.3 * u, atol=1e-9)
    np.testing.assert_allclose(X_WG[-1, :3, :3], R_end, atol=1e-9)
    speed = np.linalg.norm(V_WG[:, 3:], axis=1)
    assert speed.max() <= limits.v_max * (1 + 1e-9)
    assert speed.max() > 0.99 * limits.v_max  # 0.3 m is long enough to cruise
    assert np.linalg.norm(V_WG[:, :3], axis=1).max() <= limits.w_max * (1 + 1e-9)
    acceleration = np.linalg.norm(np.diff(V_WG[:, 3:], axis=0), axis=1) / DT
    assert acceleration.max() <= limits.a_max * (1 + 1e-6)
    # The reported spatial velocity is the derivative of the poses.
    v_fd = np.diff(X_WG[:, :3, 3], axis=0) / DT
    np.testing.assert_allclose(v_fd, 0.5 * (V_WG[1:, 3:] + V_WG[:-1, 3:]), atol=5e-4)
    k = len(ts) // 2
    w_fd = Rotation.from_matrix(X_WG[k + 1, :3, :3] @ X_WG[k, :3, :3].T).as_rotvec() / DT
    np.testing.assert_allclose(w_fd, V_WG[k, :3], atol=1e-3)


def test_a_pure_rotation_is_limited_by_the_angular_speed():
    limits = CartesianLimits.panda(velocity_scale=0.2)
    R_end = Rotation.from_euler("y", 1.0).as_matrix()
    line = plan_cartesian_line(np.eye(4), [0.0, 0.0, 1.0], 0.0, limits, R_WG_end=R_end)
    ts = np.arange(0.0, line.duration + DT, DT)
    X_WG, V_WG = line.sample_many(ts)
    np.testing.assert_allclose(X_WG[:, :3, 3], 0.0)
    angular_speed = np.linalg.norm(V_WG[:, :3], axis=1)
    assert angular_speed.max() == pytest.approx(limits.w_max, rel=1e-6)
    np.testing.assert_allclose(X_WG[-1, :3, :3], R_end, atol=1e-9)


def test_cartesian_line_rejects_bad_input():
    limits = CartesianLimits.panda()
    with pytest.raises(TrajectoryError, match="zero length"):
        plan_cartesian_line(np.eye(4), [0.0, 0.0, 0.0], 0.1, limits)
    with pytest.raises(TrajectoryError, match="distance"):
        plan_cartesian_line(np.eye(4), [1.0, 0.0, 0.0], -0.1, limits)
    with pytest.raises(TrajectoryError, match="not a rotation"):
        plan_cartesian_line(np.diag([2.0, 1.0, 1.0, 1.0]), [1.0, 0.0, 0.0], 0.1, limits)
