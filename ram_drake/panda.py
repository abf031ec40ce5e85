"""Facts about the Franka Emika Panda that the model, the controllers and the planners share.

Sources: Franka Control Interface documentation (limit tables, Craig DH parameters) and, for the
link dynamics, Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic identification of the
Franka Emika Panda robot with retrieval of feasible parameters using penalty-based optimization",
IEEE RA-L 2019 (as tabulated in franka_ros). Units are SI: m, rad, kg, s, N, Nm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NUM_JOINTS = 7
ARM_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, NUM_JOINTS + 1))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")

# Craig (modified) DH table: frame i is reached from frame i-1 by
# RotX(alpha[i]) TransX(a[i]) RotZ(theta_i) TransZ(d[i]).
DH_A = np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088])  # m
DH_D = np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0])  # m
DH_ALPHA = np.array([0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2])
FLANGE_D = 0.107  # m, link7 -> flange along z7
HAND_YAW = -np.pi / 4  # rad, the hand is mounted turned by -45 deg about the flange z axis
TCP_OFFSET = 0.1034  # m, flange -> centre between the fingertips along the hand z axis

Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])  # rad
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])  # rad
DQ_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # rad/s
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2
DDDQ_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])  # rad/s^3
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # Nm
DTAU_MAX = 1000.0  # Nm/s, on every joint

CARTESIAN_V_MAX = 1.7  # m/s, translational
CARTESIAN_A_MAX = 13.0  # m/s^2, translational
CARTESIAN_W_MAX = 2.5  # rad/s, rotational

FINGER_TRAVEL = 0.04  # m, each finger: 0 (closed) .. 0.04 (open)
HAND_OPENING_MAX = 2 * FINGER_TRAVEL  # m
FINGER_V_MAX = 0.2  # m/s per finger (Franka Hand documentation: 0.05 m/s per side nominal)
GRASP_FORCE_MAX = 70.0  # N, continuous

# The "ready" pose used by Franka's own examples.
Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])  # rad


@dataclass(frozen=True)
class LinkInertia:
    """Dynamic parameters of one link, expressed in the link's own (DH) frame."""

    mass: float  # kg
    com: tuple[float, float, float]  # m
    inertia: tuple[float, float, float, float, float, float]  # kg m^2: ixx iyy izz ixy ixz iyz


# Gaz et al. 2019, link0..link7, then the hand (franka_ros).
LINK_INERTIAS = {
    "panda_link0": LinkInertia(
        0.629769, (-0.041018, -0.00014, 0.049974), (0.00315, 0.00388, 0.004285, 8.29e-7, 0.00015, 8.23e-6)
    ),
    "panda_link1": LinkInertia(
        4.970684, (0.003875, 0.002081, -0.04762), (0.70337, 0.70661, 0.009117, -0.000139, 0.006772, 0.019169)
    ),
    "panda_link2": LinkInertia(
        0.646926,
        (-0.003141, -0.02872, 0.003495),
        (0.007962, 0.02811, 0.025995, -0.003925, 0.010254, 0.000704),
    ),
    "panda_link3": LinkInertia(
        3.228604,
        (0.027518, 0.039252, -0.066502),
        (0.037242, 0.036155, 0.01083, -0.004761, -0.011396, -0.012805),
    ),
    "panda_link4": LinkInertia(
        3.587895,
        (-0.05317, 0.104419, 0.027454),
        (0.025853, 0.019552, 0.028323, 0.007796, -0.001332, 0.008641),
    ),
    "panda_link5": LinkInertia(
        1.225946,
        (-0.011953, 0.041065, -0.038437),
        (0.035549, 0.029474, 0.008627, -0.002117, -0.004037, 0.000229),
    ),
    "panda_link6": LinkInertia(
        1.666555,
        (0.060149, -0.014117, -0.010517),
        (0.001964, 0.004354, 0.005433, 0.000109, -0.001158, 0.000341),
    ),
    "panda_link7": LinkInertia(
        0.735522,
        (0.010517, -0.004252, 0.061597),
        (0.012516, 0.010027, 0.004815, -0.000428, -0.001196, -0.000741),
    ),
    "panda_hand": LinkInertia(0.73, (-0.01, 0.0, 0.03), (0.001, 0.0025, 0.0017, 0.0, 0.0, 0.0)),
}
FINGER_MASS = 0.015  # kg, each finger


def dh_transform(a: float, d: float, alpha: float, theta: np.ndarray | float) -> np.ndarray:
    """Homogeneous transform of one Craig DH step: RotX(alpha) TransX(a) RotZ(theta) TransZ(d);
    (..., 4, 4) for angles theta of shape (...)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    theta = np.asarray(theta, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    X = np.zeros(theta.shape + (4, 4))
    X[..., 0, 0], X[..., 0, 1], X[..., 0, 3] = ct, -st, a
    X[..., 1, 0], X[..., 1, 1], X[..., 1, 2], X[..., 1, 3] = st * ca, ct * ca, -sa, -d * sa
    X[..., 2, 0], X[..., 2, 1], X[..., 2, 2], X[..., 2, 3] = st * sa, ct * sa, ca, d * ca
    X[..., 3, 3] = 1.0
    return X


def forward_kinematics_dh(q: np.ndarray) -> list[np.ndarray]:
    """Poses X_0i of link frames 1..7, the flange and the TCP in the base frame (4x4 each; (S, 4, 4)
    each for S postures q of shape (S, 7)).

    Returns nine transforms: link1..link7, flange, TCP.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != NUM_JOINTS:
        raise ValueError(f"expected {NUM_JOINTS} joint angles (or S x {NUM_JOINTS}), got shape {q.shape}")
    X = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    poses = []
    for i in range(NUM_JOINTS):
        X = X @ dh_transform(DH_A[i], DH_D[i], DH_ALPHA[i], q[..., i])
        poses.append(X)
    X_flange = X @ dh_transform(0.0, FLANGE_D, 0.0, 0.0)
    poses.append(X_flange)
    X_tcp = X_flange @ dh_transform(0.0, TCP_OFFSET, 0.0, HAND_YAW)
    poses.append(X_tcp)
    return poses


# The link shells of models/panda (generate_panda.py): a cylinder along each link from its joint to
# the next (link7: to the flange), radius by link 0..7; the collision capsule is the shell's axis
# with SHELL_COLLISION_SCALE of its radius.
LINK_SHELL_RADII = (0.055, 0.055, 0.055, 0.055, 0.055, 0.045, 0.045, 0.045)  # m
SHELL_COLLISION_SCALE = 0.9
LINK0_SHELL_START_Z = 0.1  # m: link0's shell starts above the base box


def arm_capsules(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm links' collision capsules at q, in the base frame: starts (L, 3), ends (L, 3), radii
    (L,), links 0..7 without the zero-length ones (link1 and link5); starts and ends (S, L, 3) for S
    postures q (S, 7)."""
    frames = forward_kinematics_dh(q)  # link1..link7, flange, TCP
    base = np.broadcast_to([0.0, 0.0, LINK0_SHELL_START_Z], frames[0].shape[:-2] + (3,))
    origins = [base] + [X[..., :3, 3] for X in frames[:8]]  # base, link1..link7, flange
    # link0's shell runs from above the base box to link1's origin, link k's from its origin to the next
    starts = np.stack(origins[:8], axis=-2)
    ends = np.stack(origins[1:9], axis=-2)
    keep = np.linalg.norm(ends - starts, axis=-1).reshape(-1, 8)[0] > 1e-9  # the same for every q
    radii = SHELL_COLLISION_SCALE * np.array(LINK_SHELL_RADII)
    return starts[..., keep, :], ends[..., keep, :], radii[keep]


def inertia_is_physical(inertia: tuple[float, ...]) -> bool:
    """True when the rotational inertia is positive definite and meets the triangle inequality."""
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    matrix = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    principal = np.linalg.eigvalsh(matrix)
    if np.any(principal <= 0):
        return False
    a, b, c = principal
    return a + b >= c and a + c >= b and b + c >= a
