"""Impedance laws on systems with known dynamics: step responses, nullspace consistency, torque limits."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ram_drake.control.impedance import (
    CartesianImpedanceGains,
    ImpedanceError,
    JointImpedanceGains,
    cartesian_impedance_torque,
    joint_impedance_torque,
    limit_torque,
    nullspace_projector_transpose,
    pose_error,
)
from ram_drake.panda import DTAU_MAX, Q_HOME, TAU_MAX, forward_kinematics_dh

DT = 1e-3  # s, integration and control period
GRAVITY = 9.81  # m/s^2


def two_link_dynamics(q, dq, masses=(1.0, 0.8), lengths=(0.4, 0.3)):
    """Planar arm in a vertical plane, point masses at the link ends: M(q), C(q, dq) dq, tau_g(q)."""
    (m1, m2), (l1, l2) = masses, lengths
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M = np.array(
        [
            [(m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2, m2 * l2**2 + m2 * l1 * l2 * c2],
            [m2 * l2**2 + m2 * l1 * l2 * c2, m2 * l2**2],
        ]
    )
    coriolis = m2 * l1 * l2 * s2 * np.array([-(2 * dq[0] * dq[1] + dq[1] ** 2), dq[0] ** 2])
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    tau_g = -GRAVITY * np.array([(m1 + m2) * l1 * c1 + m2 * l2 * c12, m2 * l2 * c12])
    return M, coriolis, tau_g


def test_joint_impedance_on_a_unit_inertia_settles_without_overshoot():
    gains = JointImpedanceGains.from_stiffness(np.full(7, 100.0))
    q, dq = np.zeros(7), np.zeros(7)
    step = np.linspace(0.05, 0.3, 7)
    trace = []
    for _ in range(1500):
        tau = joint_impedance_torque(q, dq, step, np.zeros(7), gains, coriolis=np.zeros(7))
        dq = dq + DT * tau  # M = I
        q = q + DT * dq
        trace.append(q.copy())
    trace = np.array(trace)
    assert np.all(trace.max(axis=0) <= 1.05 * step)
    np.testing.assert_allclose(q, step, rtol=0.01)


def test_joint_impedance_with_compensation_holds_a_two_link_arm_against_gravity():
    gains = JointImpedanceGains.from_stiffness(np.array([100.0, 60.0]))
    q, dq = np.array([-0.5, 0.3]), np.zeros(2)
    q_desired = np.array([0.4, 0.9])
    trace = []
    for _ in range(3000):
        M, coriolis, tau_g = two_link_dynamics(q, dq)
        tau = joint_impedance_torque(q, dq, q_desired, np.zeros(2), gains, coriolis, tau_g)
        ddq = np.linalg.solve(M, tau + tau_g - coriolis)
        dq = dq + DT * ddq
        q = q + DT * dq
        trace.append(q.copy())
    trace = np.array(trace)
    start = np.array([-0.5, 0.3])
    overshoot = (trace - q_desired) * np.sign(q_desired - start)
    assert overshoot.max() <= 0.05 * np.abs(q_desired - start).max()
    np.testing.assert_allclose(q, q_desired, atol=1e-4)  # gravity compensated: no steady error
    # Without the gravity term the arm sags by K^-1 tau_g (sanity check that gravity matters here).
    M, coriolis, tau_g = two_link_dynamics(q_desired, np.zeros(2))
    tau = joint_impedance_torque(q_desired, np.zeros(2), q_desired, np.zeros(2), gains, coriolis)
    assert np.abs(tau + tau_g).max() > 1.0


def test_cartesian_impedance_moves_a_free_body_to_the_goal_without_overshoot():
    """A unit-mass body with unit inertia about its centre (a sphere): J = I, M = I, no gyroscopic term."""
    gains = CartesianImpedanceGains.isotropic()  # 600 N/m, 30 Nm/rad, 2 sqrt(K) damping
    X_WG = np.eye(4)
    X_WGd = np.eye(4)
    X_WGd[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.3]).as_matrix()
    X_WGd[:3, 3] = [0.1, -0.05, 0.0]
    V = np.zeros(6)
    travel, angle = [], []
    for _ in range(1500):
        tau = cartesian_impedance_torque(
            X_WG, X_WGd, np.eye(6), np.zeros(6), V, np.zeros(6), gains, coriolis=np.zeros(6)
        )
        V = V + DT * tau
        X_WG[:3, 3] += DT * V[3:]
        X_WG[:3, :3] = Rotation.from_rotvec(DT * V[:3]).as_matrix() @ X_WG[:3, :3]
        travel.append(X_WG[:3, 3].copy())
        angle.append(Rotation.from_matrix(X_WG[:3, :3]).as_rotvec()[2])
    travel = np.array(travel)
    assert travel[:, 0].max() <= 0.105 and travel[:, 1].min() >= -0.0525
    assert max(angle) <= 1.05 * 0.3
    np.testing.assert_allclose(pose_error(X_WG, X_WGd), 0.0, atol=1e-3)


def panda_tcp_jacobian(q):
    """Spatial Jacobian [w; v] (6, 7) of the Panda TCP, in the base frame, by central differences."""
    J = np.zeros((6, 7))
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        X_plus, X_minus = forward_kinematics_dh(q + dq)[-1], forward_kinematics_dh(q - dq)[-1]
        J[:3, i] = Rotation.from_matrix(X_plus[:3, :3] @ X_minus[:3, :3].T).as_rotvec() / (2 * h)
        J[3:, i] = (X_plus[:3, 3] - X_minus[:3, 3]) / (2 * h)
    return J


def random_spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_static_cartesian_torque_produces_exactly_the_stiffness_wrench():
    q = Q_HOME + np.array([0.1, 0.2, -0.1, 0.3, 0.1, -0.2, 0.2])
    J = panda_tcp_jacobian(q)
    X_WG = forward_kinematics_dh(q)[-1]
    X_WGd = X_WG.copy()
    X_WGd[:3, 3] += [0.02, -0.01, 0.03]
    X_WGd[:3, :3] = Rotation.from_rotvec([0.05, 0.0, -0.1]).as_matrix() @ X_WG[:3, :3]
    gains = CartesianImpedanceGains.isotropic()
    q_nullspace = Q_HOME  # away from q: the nullspace term is active
    tau = cartesian_impedance_torque(X_WG, X_WGd, J, q, np.zeros(7), q_nullspace, gains, np.zeros(7))
    wrench = np.linalg.pinv(J).T @ tau
    np.testing.assert_allclose(wrench, gains.stiffness @ pose_error(X_WG, X_WGd), atol=1e-8)
    np.testing.assert_allclose(wrench[3:], 600.0 * np.array([0.02, -0.01, 0.03]), atol=1e-8)


def test_nullspace_torques_create_no_task_force_or_acceleration():
    rng = np.random.default_rng(3)
    J = panda_tcp_jacobian(Q_HOME)
    tau_ns = rng.normal(size=7)
    N_T = nullspace_projector_transpose(J)
    assert np.abs(N_T @ tau_ns).max() > 0.1  # not trivially zero
    np.testing.assert_allclose(np.linalg.pinv(J).T @ (N_T @ tau_ns), 0.0, atol=1e-10)
    M = random_spd(rng, 7)
    N_T_dynamic = nullspace_projector_transpose(J, M)
    Lambda = np.linalg.inv(J @ np.linalg.solve(M, J.T))
    J_dynamic_pinv_T = Lambda @ J @ np.linalg.inv(M)
    np.testing.assert_allclose(J_dynamic_pinv_T @ (N_T_dynamic @ tau_ns), 0.0, atol=1e-10)
    np.testing.assert_allclose(J @ np.linalg.solve(M, N_T_dynamic @ tau_ns), 0.0, atol=1e-10)


def test_pull_gains_are_stiff_along_and_soft_across():
    u = np.array([1.0, 2.0, 0.0]) / np.sqrt(5.0)
    w = np.array([-2.0, 1.0, 0.0]) / np.sqrt(5.0)
    gains = CartesianImpedanceGains.for_pull(u * 3.0, along=600.0, across=50.0)
    K, D = gains.stiffness[3:, 3:], gains.damping[3:, 3:]
    np.testing.assert_allclose(K @ u, 600.0 * u)
    np.testing.assert_allclose(K @ w, 50.0 * w)
    np.testing.assert_allclose(K @ [0, 0, 1.0], [0, 0, 50.0])
    np.testing.assert_allclose(D @ u, 2 * np.sqrt(600.0) * u)
    np.testing.assert_allclose(D @ w, 2 * np.sqrt(50.0) * w)
    np.testing.assert_allclose(gains.stiffness[:3, :3], 30.0 * np.eye(3))
    with pytest.raises(ImpedanceError, match="non-zero"):
        CartesianImpedanceGains.for_pull(np.zeros(3))


def test_pose_error_is_the_world_frame_rotation_vector():
    X_WG = np.eye(4)
    X_WG[:3, :3] = Rotation.from_euler("x", 1.0).as_matrix()
    X_WGd = np.eye(4)
    X_WGd[:3, :3] = Rotation.from_euler("z", 0.4).as_matrix() @ X_WG[:3, :3]
    X_WGd[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(pose_error(X_WG, X_WGd), [0, 0, 0.4, 1.0, 2.0, 3.0], atol=1e-12)


def test_limit_torque_holds_saturation_and_rate_exactly():
    step = DTAU_MAX * DT  # 1 Nm per 1 ms tick
    np.testing.assert_array_equal(limit_torque(np.full(7, 100.0), np.zeros(7), DT), np.full(7, step))
    near_max = TAU_MAX - 0.5
    np.testing.assert_array_equal(limit_torque(np.full(7, 200.0), near_max, DT), TAU_MAX)
    np.testing.assert_array_equal(limit_torque(-np.full(7, 200.0), -near_max, DT), -TAU_MAX)
    rng = np.random.default_rng(0)
    for _ in range(200):
        tau_prev = rng.uniform(-TAU_MAX, TAU_MAX)
        tau = tau_prev + rng.normal(scale=2.0, size=7)
        limited = limit_torque(tau, tau_prev, DT)
        assert np.all(np.abs(limited - tau_prev) <= step + 1e-12)
        assert np.all(np.abs(limited) <= TAU_MAX)
        inside = (np.abs(tau - tau_prev) <= step) & (np.abs(tau) <= TAU_MAX)
        np.testing.assert_array_equal(limited[inside], tau[inside])
    with pytest.raises(ImpedanceError, match="dt"):
        limit_torque(np.zeros(7), np.zeros(7), 0.0)


def test_malformed_inputs_raise_impedance_errors():
    gains = JointImpedanceGains.from_stiffness(np.full(7, 100.0))
    with pytest.raises(ImpedanceError, match="q_desired must have 7 entries"):
        joint_impedance_torque(np.zeros(7), np.zeros(7), np.zeros(6), np.zeros(7), gains, np.zeros(7))
    with pytest.raises(ImpedanceError, match="J_WG must be"):
        cartesian_impedance_torque(
            np.eye(4),
            np.eye(4),
            np.eye(7),
            np.zeros(7),
            np.zeros(7),
            np.zeros(7),
            CartesianImpedanceGains.isotropic(),
            np.zeros(7),
        )
