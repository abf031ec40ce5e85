"""Time-optimal, jerk-limited trajectories for the Panda: joint-space motions and straight Cartesian lines.

Joint motions are planned with ruckig (Community edition, offline `Ruckig(dofs).calculate`) within
the Panda's velocity, acceleration and jerk limits, scaled down as real Panda users do. The free
ruckig checks neither joint position limits nor intermediate waypoints, so this module adds both:
every planned segment's per-joint position extrema must stay inside [Q_MIN, Q_MAX] (less a margin),
and multi-waypoint motions are chains of single segments whose states join continuously.

Cartesian lines (approach, retreat, pull) are a 1-D ruckig profile of a path parameter s in [0, 1]
along a straight line of length L, with the orientation turned about one fixed axis in proportion to
s; the caller converts the gripper poses X_WG(t) to joints (IK / differential IK).

Units: rad, rad/s, rad/s^2, rad/s^3 for joints; m, m/s, m/s^2, m/s^3 and rad, rad/s for Cartesian
motion; seconds for time. Spatial velocities follow Drake: V_WG = [w_WG; v_WG] (rotational part
first), both expressed in the world frame W, v_WG the velocity of the gripper frame's origin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory
from scipy.spatial.transform import Rotation

from ram_drake.control.vectors import as_vector
from ram_drake.panda import (
    ARM_JOINT_NAMES,
    CARTESIAN_A_MAX,
    CARTESIAN_V_MAX,
    CARTESIAN_W_MAX,
    DDDQ_MAX,
    DDQ_MAX,
    DQ_MAX,
    Q_MAX,
    Q_MIN,
)

# Franka Control Interface Cartesian limits that ram_drake.panda does not list.
CARTESIAN_J_MAX = 6500.0  # m/s^3, translational jerk
CARTESIAN_ALPHA_MAX = 25.0  # rad/s^2, rotational acceleration
CARTESIAN_ROT_J_MAX = 12500.0  # rad/s^3, rotational jerk

# Relative slack when comparing sampled states with limits (ruckig's floating-point round-off).
LIMIT_TOLERANCE = 1e-6


class TrajectoryError(RuntimeError):
    """ruckig could not plan a motion, or its input (state, goal, limits) is malformed."""


class JointLimitError(ValueError):
    """A start, a goal or a planned motion leaves the joint position limits."""


@dataclass(frozen=True)
class JointLimits:
    """Per-joint planning limits: positions (rad) and the bounds on |dq|, |ddq|, |dddq|.

    position_margin (rad) keeps goals and planned extrema that far inside [q_min, q_max].
    """

    q_min: np.ndarray  # rad
    q_max: np.ndarray  # rad
    dq_max: np.ndarray  # rad/s
    ddq_max: np.ndarray  # rad/s^2
    dddq_max: np.ndarray  # rad/s^3
    position_margin: float = 0.0  # rad
    joint_names: tuple[str, ...] = ARM_JOINT_NAMES

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        arrays = {
            "q_min": self.q_min,
            "q_max": self.q_max,
            "dq_max": self.dq_max,
            "ddq_max": self.ddq_max,
            "dddq_max": self.dddq_max,
        }
        for name, value in arrays.items():
            if np.shape(value) != (n,) or not np.all(np.isfinite(value)):
                raise TrajectoryError(f"{name} must hold {n} finite values (one per joint), got {value}")
        if np.any(np.asarray(self.q_min) + 2 * self.position_margin >= self.q_max):
            raise TrajectoryError("every joint needs q_min + 2 * position_margin < q_max")
        for name in ("dq_max", "ddq_max", "dddq_max"):
            if np.any(np.asarray(arrays[name]) <= 0):
                raise TrajectoryError(f"{name} must be positive on every joint, got {arrays[name]}")

    @classmethod
    def panda(
        cls,
        velocity_scale: float = 0.5,
        acceleration_scale: float = 0.3,
        jerk_scale: float = 0.3,
        position_margin: float = 0.0,
    ) -> JointLimits:
        """The Panda's datasheet limits, derivatives scaled by factors in (0, 1]."""
        for name, scale in (
            ("velocity_scale", velocity_scale),
            ("acceleration_scale", acceleration_scale),
            ("jerk_scale", jerk_scale),
        ):
            if not 0.0 < scale <= 1.0:
                raise TrajectoryError(f"{name} must be in (0, 1], got {scale}")
        if position_margin < 0:
            raise TrajectoryError(f"position_margin must be >= 0 rad, got {position_margin}")
        return cls(
            Q_MIN.copy(),
            Q_MAX.copy(),
            velocity_scale * DQ_MAX,
            acceleration_scale * DDQ_MAX,
            jerk_scale * DDDQ_MAX,
            position_margin,
        )

    @property
    def num_joints(self) -> int:
        return len(self.q_min)


@dataclass(frozen=True)
class JointState:
    """Joint positions (rad), velocities (rad/s) and accelerations (rad/s^2)."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    @classmethod
    def at_rest(cls, q: np.ndarray) -> JointState:
        q = np.asarray(q, dtype=float)
        return cls(q, np.zeros_like(q), np.zeros_like(q))


def _segment_position_extrema(segment: Trajectory) -> np.ndarray:
    """(2, dofs) min and max position of one ruckig segment.

    Walks each DoF's constant-jerk phases (the brake pre-trajectory first, if any) and takes the
    position at every phase boundary and wherever the velocity crosses zero inside a phase. Done here
    because ruckig 0.19.4's Trajectory.position_extrema misses extrema of motions that start moving
    (it reported 2.85 rad for a joint that reached 2.96 rad).
    """
    extrema = []
    final_positions = segment.at_time(segment.duration)[0]
    for profile, q_final in zip(segment.profiles[0], np.atleast_1d(final_positions), strict=True):
        brake = profile.brake
        if brake.duration > 0:
            p, v, a = brake.p[0], brake.v[0], brake.a[0]
            phases = list(zip(brake.t, brake.j, strict=True)) + list(zip(profile.t, profile.j, strict=True))
        else:
            p, v, a = profile.p[0], profile.v[0], profile.a[0]
            phases = list(zip(profile.t, profile.j, strict=True))
        positions = [p, q_final]
        for duration, jerk in phases:
            # v(t) = v + a t + jerk t^2 / 2 = 0 inside (0, duration)
            roots = np.roots([0.5 * jerk, a, v]) if abs(jerk) > 0 or abs(a) > 0 else np.array([])
            for t in roots[np.isreal(roots)].real:
                if 0.0 < t < duration:
                    positions.append(p + v * t + a * t**2 / 2 + jerk * t**3 / 6)
            p, v, a = (
                p + v * duration + a * duration**2 / 2 + jerk * duration**3 / 6,
                v + a * duration + jerk * duration**2 / 2,
                a + jerk * duration,
            )
            positions.append(p)
        extrema.append((min(positions), max(positions)))
    return np.array(extrema).T


class JointTrajectory:
    """A piecewise jerk-limited joint trajectory: ruckig segments played one after another.

    Time runs from 0 to `duration` (s); sampling before 0 gives the start state, after the end the
    final state held (velocity and acceleration as the last segment ends them).
    """

    def __init__(self, segments: Sequence[Trajectory], tolerance: float = 1e-9):
        if not segments:
            raise TrajectoryError("a JointTrajectory needs at least one segment")
        self._segments = list(segments)
        for k in range(1, len(self._segments)):
            end = np.array(self._segments[k - 1].at_time(self._segments[k - 1].duration))
            start = np.array(self._segments[k].at_time(0.0))
            if end.shape != start.shape or not np.allclose(end, start, atol=tolerance, rtol=0.0):
                raise TrajectoryError(
                    f"segment {k} does not start where segment {k - 1} ends (q, dq, ddq differ by "
                    f"{np.abs(end - start).max():.3g}); plan each segment from the previous final state"
                )
        durations = np.array([segment.duration for segment in self._segments])
        self._start_times = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        self._duration = float(durations.sum())

    @property
    def duration(self) -> float:
        """Total time (s)."""
        return self._duration

    @property
    def num_segments(self) -> int:
        return len(self._segments)

    @property
    def segment_start_times(self) -> np.ndarray:
        """Start time (s) of each segment."""
        return self._start_times.copy()

    @property
    def segments(self) -> list[Trajectory]:
        return list(self._segments)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at time t (s)."""
        t = min(max(float(t), 0.0), self._duration)
        k = int(np.searchsorted(self._start_times, t, side="right") - 1)
        q, dq, ddq = self._segments[k].at_time(t - self._start_times[k])
        return np.array(q), np.array(dq), np.array(ddq)

    def sample_many(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at each time of ts (N,), as three (N, num_joints) arrays."""
        ts = np.clip(np.asarray(ts, dtype=float).reshape(-1), 0.0, self._duration)
        segment_of = np.searchsorted(self._start_times, ts, side="right") - 1
        states = np.array(
            [self._segments[k].at_time(t - self._start_times[k]) for k, t in zip(segment_of, ts, strict=True)]
        )
        states = states.reshape(len(ts), 3, -1)
        return states[:, 0], states[:, 1], states[:, 2]

    def final_state(self) -> JointState:
        q, dq, ddq = self.sample(self._duration)
        return JointState(q, dq, ddq)

    def position_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint (min, max) position (rad) over the whole trajectory, exact from the jerk profiles."""
        extrema = np.array([_segment_position_extrema(segment) for segment in self._segments])
        return extrema[:, 0].min(axis=0), extrema[:, 1].max(axis=0)

    @classmethod
    def chain(cls, trajectories: Sequence[JointTrajectory]) -> JointTrajectory:
        """One trajectory playing several in turn; each must start in the state the previous ends in."""
        return cls([segment for trajectory in trajectories for segment in trajectory.segments])


def _check_inside(
    what: str, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, limits: JointLimits
) -> None:
    for i in range(limits.num_joints):
        if q[i] < lower[i] or q[i] > upper[i]:
            bound, side = (lower[i], "lower") if q[i] < lower[i] else (upper[i], "upper")
            raise JointLimitError(
                f"{what} of {limits.joint_names[i]} is {q[i]:.4f} rad, beyond its {side} limit "
                f"{bound:.4f} rad (joint range [{limits.q_min[i]:.4f}, {limits.q_max[i]:.4f}] rad, margin "
                f"{limits.position_margin} rad)"
            )


def _check_within_rate(
    what: str, values: np.ndarray, bound: np.ndarray, unit: str, limits: JointLimits
) -> None:
    over = np.abs(values) > bound * (1 + LIMIT_TOLERANCE)
    if np.any(over):
        i = int(np.argmax(over))
        raise TrajectoryError(
            f"{what} of {limits.joint_names[i]} is {values[i]:.4f} {unit}, beyond the planning limit "
            f"{bound[i]:.4f} {unit}; lower it or raise the limit scale factors"
        )


def plan_joint_motion(
    start: JointState,
    q_goal: np.ndarray,
    limits: JointLimits,
    dq_goal: np.ndarray | None = None,
) -> JointTrajectory:
    """The time-optimal jerk-limited motion from `start` to rest (or to dq_goal) at q_goal; from
    rest to rest along the straight line from start.q to q_goal.

    Raises JointLimitError when the start lies outside [q_min, q_max], the goal outside the limits
    shrunk by the margin, or the planned motion's position extrema leave them (for example a start
    moving fast towards a limit); TrajectoryError when ruckig rejects the input or cannot plan, or
    the start's velocity or acceleration exceeds the planning limits. A start that cannot avoid
    passing dq_max (at the limit and still accelerating) is braked by ruckig at full jerk and
    exceeds dq_max for its first milliseconds.
    """
    n = limits.num_joints
    q0 = as_vector("start q", start.q, n, TrajectoryError)
    dq0 = as_vector("start dq", start.dq, n, TrajectoryError)
    ddq0 = as_vector("start ddq", start.ddq, n, TrajectoryError)
    q1 = as_vector("goal q", q_goal, n, TrajectoryError)
    dq1 = np.zeros(n) if dq_goal is None else as_vector("goal dq", dq_goal, n, TrajectoryError)
    lower = limits.q_min + limits.position_margin
    upper = limits.q_max - limits.position_margin
    _check_inside("start position", q0, limits.q_min, limits.q_max, limits)
    _check_inside("goal position", q1, lower, upper, limits)
    _check_within_rate("start velocity", dq0, limits.dq_max, "rad/s", limits)
    _check_within_rate("start acceleration", ddq0, limits.ddq_max, "rad/s^2", limits)
    _check_within_rate("goal velocity", dq1, limits.dq_max, "rad/s", limits)

    inp = InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q0, dq0, ddq0
    inp.target_position, inp.target_velocity, inp.target_acceleration = q1, dq1, np.zeros(n)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = limits.dq_max, limits.ddq_max, limits.dddq_max
    # The joints in phase: from rest to rest the motion follows the straight line in joint space, the
    # way the planners check against the scene (control/clearance.py), in the same time-optimal
    # duration; where phases cannot be matched (a moving start) ruckig synchronises the time only.
    inp.synchronization = Synchronization.Phase
    segment = Trajectory(n)
    try:
        result = Ruckig(n).calculate(inp, segment)
    except RuckigError as error:
        raise TrajectoryError(f"ruckig rejected the motion: {str(error).strip()}") from error
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"ruckig could not plan the motion ({result.name}); check the goal and limits")

    # A start inside the margin band may move away from its limit: allow the start value itself.
    trajectory = JointTrajectory([segment])
    q_low, q_high = trajectory.position_extrema()
    _check_inside("planned position extremum (low)", q_low, np.minimum(lower, q0), upper, limits)
    _check_inside("planned position extremum (high)", q_high, lower, np.maximum(upper, q0), limits)
    return trajectory


def plan_joint_waypoints(
    start: JointState,
    waypoints: Sequence[np.ndarray],
    limits: JointLimits,
    waypoint_velocities: Sequence[np.ndarray | None] | None = None,
) -> JointTrajectory:
    """Pass through each waypoint in turn (at rest, or at the given velocity), ending at rest.

    Each segment is planned from the previous segment's final state, so q, dq and ddq are
    continuous; the last waypoint's velocity is always zero.
    """
    if len(waypoints) == 0:
        raise TrajectoryError("plan_joint_waypoints needs at least one waypoint")
    if waypoint_velocities is None:
        waypoint_velocities = [None] * len(waypoints)
    if len(waypoint_velocities) != len(waypoints):
        raise TrajectoryError(
            f"got {len(waypoint_velocities)} waypoint velocities for {len(waypoints)} waypoints"
        )
    pieces = []
    state = start
    for k, (q_goal, dq_goal) in enumerate(zip(waypoints, waypoint_velocities, strict=True)):
        is_last = k == len(waypoints) - 1
        piece = plan_joint_motion(state, q_goal, limits, None if is_last else dq_goal)
        pieces.append(piece)
        state = piece.final_state()
    return JointTrajectory.chain(pieces)


@dataclass(frozen=True)
class LimitViolation:
    """The sample closest to (or furthest past) a limit.

    ratio: |value| / limit for velocity, acceleration and jerk; for positions the distance from the
    middle of the joint range over half the range. ratio > 1 means the limit is violated.
    """

    quantity: str  # "position", "velocity", "acceleration" or "jerk"
    joint_name: str
    time: float  # s
    value: float  # rad, rad/s, rad/s^2 or rad/s^3
    limit: float  # the bound that value is compared with, same unit
    ratio: float

    @property
    def violated(self) -> bool:
        return self.ratio > 1.0 + LIMIT_TOLERANCE


def worst_limit_violation(
    ts: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, limits: JointLimits
) -> LimitViolation:
    """Check sampled joint states (N times, (N, n) arrays) against all of `limits`.

    Jerk is the finite difference of ddq between consecutive samples (exact for ruckig's piecewise
    constant jerk). Returns the worst sample over every quantity; test `.violated`.
    """
    ts = np.asarray(ts, dtype=float).reshape(-1)
    q, dq, ddq = (np.asarray(x, dtype=float) for x in (q, dq, ddq))
    expected = (len(ts), limits.num_joints)
    if any(x.shape != expected for x in (q, dq, ddq)):
        raise TrajectoryError(f"q, dq, ddq must each be {expected}, got {q.shape}, {dq.shape}, {ddq.shape}")
    if len(ts) < 2 or np.any(np.diff(ts) <= 0):
        raise TrajectoryError("need at least two samples at strictly increasing times")
    middle = 0.5 * (limits.q_min + limits.q_max)
    half_range = 0.5 * (limits.q_max - limits.q_min)
    dddq = np.diff(ddq, axis=0) / np.diff(ts)[:, None]
    t_jerk = 0.5 * (ts[1:] + ts[:-1])
    candidates = []
    for quantity, values, times, ratios, bound in (
        ("position", q, ts, np.abs(q - middle) / half_range, None),
        ("velocity", dq, ts, np.abs(dq) / limits.dq_max, limits.dq_max),
        ("acceleration", ddq, ts, np.abs(ddq) / limits.ddq_max, limits.ddq_max),
        ("jerk", dddq, t_jerk, np.abs(dddq) / limits.dddq_max, limits.dddq_max),
    ):
        k, i = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
        value = float(values[k, i])
        if bound is None:
            limit = float(limits.q_max[i] if value > middle[i] else limits.q_min[i])
        else:
            limit = float(bound[i])
        candidates.append(
            LimitViolation(
                quantity, limits.joint_names[i], float(times[k]), value, limit, float(ratios[k, i])
            )
        )
    return max(candidates, key=lambda violation: violation.ratio)


@dataclass(frozen=True)
class CartesianLimits:
    """Bounds on the gripper's translational and rotational speed, acceleration and jerk."""

    v_max: float  # m/s
    a_max: float  # m/s^2
    j_max: float  # m/s^3
    w_max: float  # rad/s
    alpha_max: float  # rad/s^2
    rot_j_max: float  # rad/s^3

    @classmethod
    def panda(
        cls, velocity_scale: float = 0.5, acceleration_scale: float = 0.3, jerk_scale: float = 0.3
    ) -> CartesianLimits:
        """The Panda's Cartesian limits (Franka Control Interface), scaled by factors in (0, 1]."""
        for name, scale in (
            ("velocity_scale", velocity_scale),
            ("acceleration_scale", acceleration_scale),
            ("jerk_scale", jerk_scale),
        ):
            if not 0.0 < scale <= 1.0:
                raise TrajectoryError(f"{name} must be in (0, 1], got {scale}")
        return cls(
            velocity_scale * CARTESIAN_V_MAX,
            acceleration_scale * CARTESIAN_A_MAX,
            jerk_scale * CARTESIAN_J_MAX,
            velocity_scale * CARTESIAN_W_MAX,
            acceleration_scale * CARTESIAN_ALPHA_MAX,
            jerk_scale * CARTESIAN_ROT_J_MAX,
        )


class CartesianLineTrajectory:
    """X_WG(t) moving the gripper origin along a straight line while turning about one fixed axis.

    The path parameter s(t) in [0, 1] is a time-optimal jerk-limited rest-to-rest profile; the
    position is p_WG(s) = p_WG0 + s L u_W and the orientation R_WG(s) = exp(s theta k_W) R_WG0.
    """

    def __init__(
        self,
        X_WG_start: np.ndarray,
        direction_W: np.ndarray,
        distance: float,
        rotation_axis_angle_W: np.ndarray,
        profile: Trajectory,
    ):
        self._X_WG_start = X_WG_start
        self._direction_W = direction_W
        self._distance = distance
        self._rotation_W = rotation_axis_angle_W
        self._profile = profile

    @property
    def duration(self) -> float:
        """Time (s) from start to rest at the end pose."""
        return float(self._profile.duration)

    @property
    def direction_W(self) -> np.ndarray:
        """Unit direction of travel, world frame."""
        return self._direction_W.copy()

    @property
    def distance(self) -> float:
        """Length of the line (m)."""
        return self._distance

    def path_parameter(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, ds/dt, d2s/dt2) at the times ts (N,), s dimensionless in [0, 1]."""
        ts = np.clip(np.asarray(ts, dtype=float).reshape(-1), 0.0, self.duration)
        states = np.array([self._profile.at_time(t) for t in ts]).reshape(len(ts), 3)
        return states[:, 0], states[:, 1], states[:, 2]

    def sample_many(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses X_WG (N, 4, 4) and spatial velocities V_WG = [w; v] (N, 6), world frame, at ts."""
        s, ds, _ = self.path_parameter(ts)
        X_WG = np.repeat(self._X_WG_start[None], len(s), axis=0)
        X_WG[:, :3, 3] += (s * self._distance)[:, None] * self._direction_W
        R_turn = Rotation.from_rotvec(s[:, None] * self._rotation_W).as_matrix()
        X_WG[:, :3, :3] = R_turn @ self._X_WG_start[:3, :3]
        V_WG = np.concatenate(
            [ds[:, None] * self._rotation_W, (ds * self._distance)[:, None] * self._direction_W], axis=1
        )
        return X_WG, V_WG

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose X_WG (4, 4) and spatial velocity V_WG (6,) at time t (s)."""
        X_WG, V_WG = self.sample_many(np.array([t]))
        return X_WG[0], V_WG[0]


def _check_pose(name: str, X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise TrajectoryError(f"{name} must be a finite 4x4 pose, got shape {X.shape}")
    R = X[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise TrajectoryError(f"{name} has a rotation block that is not a rotation matrix")
    return X


def plan_cartesian_line(
    X_WG_start: np.ndarray,
    direction_W: np.ndarray,
    distance: float,
    limits: CartesianLimits,
    R_WG_end: np.ndarray | None = None,
) -> CartesianLineTrajectory:
    """A rest-to-rest straight-line motion of `distance` metres along direction_W (normalised here).

    With R_WG_end the orientation turns from X_WG_start's to R_WG_end about a fixed world axis
    (the shortest rotation), synchronised with the translation; otherwise it stays constant.
    Translational and rotational speed, acceleration and jerk stay within `limits`.
    """
    X_WG_start = _check_pose("X_WG_start", X_WG_start)
    direction_W = np.asarray(direction_W, dtype=float).reshape(-1)
    if direction_W.shape != (3,) or not np.all(np.isfinite(direction_W)):
        raise TrajectoryError(f"direction_W must be a finite 3-vector, got {direction_W}")
    norm = np.linalg.norm(direction_W)
    if norm < 1e-9:
        raise TrajectoryError("direction_W has zero length; give the direction of travel")
    if not (np.isfinite(distance) and distance >= 0):
        raise TrajectoryError(f"distance must be >= 0 m, got {distance}")
    rotation_W = np.zeros(3)
    if R_WG_end is not None:
        X_end = np.eye(4)
        X_end[:3, :3] = R_WG_end
        R_end = _check_pose("R_WG_end", X_end)[:3, :3]
        rotation_W = Rotation.from_matrix(R_end @ X_WG_start[:3, :3].T).as_rotvec()
    angle = float(np.linalg.norm(rotation_W))

    # Bounds on ds/dt, d2s/dt2, d3s/dt3 that keep both the translation and the rotation within limits.
    bounds = []
    for scale, maxima in (
        (distance, (limits.v_max, limits.a_max, limits.j_max)),
        (angle, (limits.w_max, limits.alpha_max, limits.rot_j_max)),
    ):
        if scale > 1e-12:
            bounds.append([m / scale for m in maxima])
    profile = Trajectory(1)
    if bounds:
        v_s, a_s, j_s = np.min(bounds, axis=0)
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [1.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v_s], [a_s], [j_s]
        try:
            Ruckig(1).calculate(inp, profile)
        except RuckigError as error:
            raise TrajectoryError(f"ruckig rejected the Cartesian line: {str(error).strip()}") from error
    else:
        # Nothing to move: a zero-length profile that stays at s = 0.
        inp = InputParameter(1)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0], [1.0], [1.0]
        Ruckig(1).calculate(inp, profile)
    return CartesianLineTrajectory(
        X_WG_start.copy(), direction_W / norm, float(distance), rotation_W, profile
    )
