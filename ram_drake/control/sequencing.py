"""The episode's state machine as a pure transition function, without Drake.

    plan -> perceive -> pregrasp -> approach -> close -> post_contact -> release -> retreat -> done
                                                                          (any phase -> failed)

`step(state, measurements, config, planner)` returns the next SequencerState and the Command the
arm and hand follow until the next step (every `config.update_period`); `Command.arm.sample(t)`
gives the arm's target at any time in between, cheaply (the controller asks every control tick).
ram_drake.systems.sequencer adapts it to Drake ports, as systems/controller.py adapts the
impedance laws of control/impedance.py.

What happens in each phase:
- PLAN waits for a valid measured state (a hardware driver reports zeros until the robot's first
  status), commanding damping only; then it moves to the perception posture (PERCEIVE), or, when the
  arm is already there or no posture is configured, asks the planner at once.
- PERCEIVE moves the arm out of the camera's view of the workspace, then asks the planner for the
  affordance and the grasp (or push) plan: the camera sees the object as a real setup would.
- PREGRASP (joint motion to the pre-grasp posture, through the plan's via posture when it has one),
  APPROACH (a Cartesian line to the grasp pose, the hand open), CLOSE (a grasp must end holding
  something; a push only closes the fingers).
- POST_CONTACT moves along a line in the affordance's direction with a setpoint leading the hand
  by `lead`: stiff along the line, soft across it (by default), so a drawer's slide or a door's
  hinge guides the hand. The direction is re-estimated (unless `reestimate_direction` is off: a
  lifted object is free, nothing guides the hand) from the hand's measured motion every
  `direction_window`, never turned by more than `max_direction_change` at once nor by more than
  progress / `min_turn_radius` (a joint bends a path gradually, it does not reverse it), and the
  line then restarts at the hand; the wrist turns with the direction's heading. A push first
  crosses its standoff in free space, where the motion says nothing of the surface's: its
  direction is kept until the arm has felt the contact (an external joint torque of
  `contact_torque`), then follows the surface's motion (a pushed door's contact point moves along
  the door's normal) in the windows in which it feels the surface (a hand that lost it, to a
  drawer running on ahead or off an edge, keeps its direction); its force is bounded by
  lead * stiffness_along and, until the first touch, its setpoint's speed by `max_speed`, so a
  light door is pushed, not knocked away. While the hand makes no progress the lead may grow
  (`stalled_lead_rate`, up to `max_lead`): a stiff or sticking joint is pulled harder only while
  it does not move, and the lead falls back with the next progress; a grasp that slips under such
  a pull (an end stop) ends the motion as a stall, not as a lost grasp.
  It ends after `post_contact_distance` of progress, or when no `stall_distance` of progress came
  in `stall_time` (a door shut, an end stop).
- RELEASE opens the hand (pickups keep holding and end DONE), RETREAT backs off along the hand's
  approach axis.

Failures end in FAILED with a reason: planning failures (PlanningError from the planner, or a
motion ruckig cannot plan), a missed or lost grasp. Other exceptions are programming errors and
propagate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ram_drake import panda
from ram_drake.control.impedance import CartesianImpedanceGains
from ram_drake.control.trajectory import (
    CartesianLimits,
    CartesianLineTrajectory,
    JointLimitError,
    JointLimits,
    JointState,
    JointTrajectory,
    TrajectoryError,
    plan_cartesian_line,
    plan_joint_motion,
    plan_joint_waypoints,
)
from ram_drake.messages import GraspPlan, Phase, SequencerStatus, WorldAffordance

# Where the arm waits while the camera looks: nearly upright over its base, the hand at ~0.9 m,
# so camera0 (over the robot's left shoulder) sees no robot pixel on or beside any task object
# (tests/test_perception_posture.py). From the home pose the hand hides open doors and fridge handles.
PERCEPTION_POSTURE = (0.0, -0.2, 0.0, -0.4, 0.0, 0.6, 0.785)  # rad


class PlanningError(Exception):
    """The planner could not produce an affordance or a plan; the episode fails with `reason`.

    affordance: the affordance, when it was perception that succeeded and planning that failed.
    """

    def __init__(self, reason: str, affordance: WorldAffordance | None = None):
        super().__init__(reason)
        self.reason = reason
        self.affordance = affordance


# Asked once per episode: the affordance and the plan to execute it (raises PlanningError).
Planner = Callable[[], tuple[WorldAffordance, GraspPlan]]


@dataclass(frozen=True)
class SequencerConfig:
    """Every threshold of the state machine. Units: s, m, N, N/m, rad, as each field says."""

    update_period: float = 0.01  # s between steps (phase logic and post-contact re-estimation)
    settle_time: float = 0.2  # s waited after each planned motion before the next phase
    # rad: the perception posture (7 joints); None perceives wherever the arm stands.
    perception_posture: tuple[float, ...] | None = PERCEPTION_POSTURE
    perception_tolerance: float = 0.05  # rad: an arm this close (every joint) is already there
    post_contact_distance: float = 0.25  # m of progress along the affordance after contact
    release_after: bool = True  # open the hand and retreat after the post-contact motion (not for pickup)
    grip_force: float = 40.0  # N per finger
    close_min_time: float = 0.2  # s the fingers are given to close before the grasp is judged
    close_timeout: float = 1.0  # s: a grasp not holding by then missed; a push moves on anyway
    holding_threshold: float = 0.5  # hand.grasp_state above this means holding
    min_grasp_width: float = 0.002  # m: fingers closer than this hold nothing (grasp lost)
    closed_width: float = 0.005  # m: a push's fingers are closed below this width
    lead: float = 0.05  # m: the post-contact setpoint leads the hand by this much along the direction
    # While no stall_distance of progress comes, the lead grows by this many m/s, up to max_lead, and
    # falls back to `lead` with the next progress: a stiff or sticking joint is pulled harder only
    # while it does not move (0: a fixed lead).
    stalled_lead_rate: float = 0.0
    max_lead: float = 0.10  # m
    max_speed: float = np.inf  # m/s the post-contact setpoint may advance before the first touch
    stiffness_along: float = 600.0  # N/m along the direction (force bound: lead * stiffness_along)
    stiffness_across: float = 100.0  # N/m across it: soft, so the object's joint guides the hand
    stiffness_rotational: float = 30.0  # Nm/rad of the hand's orientation during post-contact motion
    # Re-estimate the direction from the hand's motion (a joint guides a handle or a pushed point);
    # False keeps the affordance's direction: a lifted object is free, nothing guides the hand.
    reestimate_direction: bool = True
    direction_window: float = 0.05  # s: the direction is re-estimated this often
    contact_torque: float = 1.0  # Nm: an external torque this large on any joint means contact
    min_direction_motion: float = 0.003  # m of motion in a window needed to re-estimate it
    max_direction_change: float = np.deg2rad(45.0)  # rad: the most one re-estimate may turn it
    # m: a joint turns the direction by at most (progress / min_turn_radius) rad per window (a
    # handle or a pushed point lies at least this far from its hinge).
    min_turn_radius: float = 0.1
    # Re-estimates only turn the direction about world z, and the line keeps its height: a door on
    # a vertical hinge moves the pushed point horizontally (a pushing hand must not climb the door).
    turn_about_vertical: bool = False
    follow_wrist: bool = True  # turn the hand about world z with the direction's heading
    max_wrist_step: float = 0.05  # rad the wrist may turn per step
    min_horizontal_fraction: float = 0.3  # directions more vertical than this have no heading
    stall_time: float = 1.5  # s without stall_distance of progress ends the post-contact motion
    stall_distance: float = 0.005  # m
    release_min_time: float = 0.3  # s the hand is given to open
    release_timeout: float = 1.0  # s: retreat by then even if the hand is not open
    open_width: float = 0.07  # m: the hand counts as open from this width
    retreat_distance: float = 0.10  # m back along the approach axis
    joint_velocity_scale: float = 0.5  # of the Panda's limits, for joint motions
    joint_acceleration_scale: float = 0.3  # also scales jerk
    cartesian_velocity_scale: float = 0.1  # of the Panda's Cartesian limits, for lines
    cartesian_acceleration_scale: float = 0.1  # also scales jerk

    def joint_limits(self) -> JointLimits:
        return JointLimits.panda(
            velocity_scale=self.joint_velocity_scale,
            acceleration_scale=self.joint_acceleration_scale,
            jerk_scale=self.joint_acceleration_scale,
        )

    def cartesian_limits(self) -> CartesianLimits:
        return CartesianLimits.panda(
            velocity_scale=self.cartesian_velocity_scale,
            acceleration_scale=self.cartesian_acceleration_scale,
            jerk_scale=self.cartesian_acceleration_scale,
        )


@dataclass(frozen=True)
class Measurements:
    """What the state machine reads each step: time (s), measured joints (rad), the TCP pose X_WG
    computed from them (4x4), hand width (m) and grasp state (hand.grasp_state), whether q is a
    real measurement yet (a hardware driver reports zeros until the robot's first status), and the
    external joint torque."""

    t: float
    q: np.ndarray
    X_WG: np.ndarray
    hand_width: float
    grasp_state: float
    state_valid: bool = True
    external_torque: float = 0.0  # Nm, the largest external torque on any joint (contact)


class _Immutable:
    """Frozen messages share their (never modified) arrays and trajectories when Drake copies the
    state: ruckig trajectories cannot be deep-copied."""

    def __deepcopy__(self, memo) -> _Immutable:
        return self


@dataclass(frozen=True)
class ArmCommand(_Immutable):
    """The arm's target until the next step.

    mode "damp": joint damping only. "joint": hold q, or follow joint_motion (started at
    start_time). "cartesian": hold X_WG (or follow line, from X_WG at start_time) with q as the
    nullspace posture; gains None means the controller's own.
    """

    mode: str
    q: np.ndarray | None = None
    X_WG: np.ndarray | None = None
    gains: CartesianImpedanceGains | None = None
    joint_motion: JointTrajectory | None = None
    line: CartesianLineTrajectory | None = None
    start_time: float = 0.0

    @property
    def time_varying(self) -> bool:
        return self.joint_motion is not None or self.line is not None

    def sample(
        self, t: float
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """(q, dq, X_WG, V_WG) at time t: joint target and rate, or TCP pose and spatial velocity
        ([w; v] in W); entries a mode does not use are None (dq None: zero)."""
        if self.joint_motion is not None:
            q, dq, _ = self.joint_motion.sample(t - self.start_time)
            return q, dq, None, None
        if self.line is not None:
            # The lines here never turn the hand, so only the path parameter needs sampling.
            s, ds, _ = self.line.path_parameter(np.array([t - self.start_time]))
            step = self.line.distance * self.line.direction_W
            X_WG = self.X_WG.copy()
            X_WG[:3, 3] += s[0] * step
            return self.q, None, X_WG, np.concatenate([np.zeros(3), ds[0] * step])
        return self.q, None, self.X_WG, None


@dataclass(frozen=True)
class Command(_Immutable):
    """The arm's target and the hand's (closed or open, with a force limit per finger in N)."""

    arm: ArmCommand
    hand_closed: bool
    grip_force: float

    @property
    def hand_width(self) -> float:
        """m: the opening the hand is commanded to."""
        return 0.0 if self.hand_closed else panda.HAND_OPENING_MAX


@dataclass(frozen=True)
class PostContactState(_Immutable):
    """The post-contact motion so far."""

    direction_W: np.ndarray  # current unit direction
    initial_direction_W: np.ndarray
    p_window_start: np.ndarray  # TCP position at the start of the current direction window
    t_window_start: float
    p_last: np.ndarray  # TCP position at the last step
    anchor_W: np.ndarray  # a point of the line the setpoint moves along (the hand where it began)
    travelled: float  # m of progress along the direction so far
    progress_time: float  # s: when stall_distance of progress was last made
    progress_travelled: float
    yaw: float  # rad the wrist has turned about world z
    R_WG_contact: np.ndarray  # the hand's orientation at contact
    gains: CartesianImpedanceGains  # stiff along direction_W, soft across it
    s_setpoint: float  # m: where the setpoint is on the line, from anchor_W along direction_W
    touched: bool  # the hand has touched the part (a grasp holds it from the start)
    window_touched: bool  # the part was felt in the current direction window (always, for a grasp)


@dataclass(frozen=True)
class SequencerState(_Immutable):
    phase: Phase
    phase_start: float  # s
    q_hold: np.ndarray | None = None  # the posture held before the grasp; None until a valid state
    X_WG_hold: np.ndarray | None = None  # the TCP pose held between motions
    plan: GraspPlan | None = None
    affordance: WorldAffordance | None = None
    joint_motion: JointTrajectory | None = None
    line: CartesianLineTrajectory | None = None
    X_WG_line_start: np.ndarray | None = None
    post_contact: PostContactState | None = None
    reason: str = ""
    history: tuple[tuple[float, str], ...] = ()  # (time, phase) at each phase change
    # Nm: the largest external joint torque while the hand moved to the grasp (PREGRASP, APPROACH),
    # where it should touch nothing: what the arm hit on its way.
    approach_torque: float = 0.0

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED)

    def status(self) -> SequencerStatus:
        details = {}
        if self.post_contact is not None:
            details["post_contact_travel_m"] = self.post_contact.travelled
        if self.plan is not None:
            details["approach_torque_nm"] = self.approach_torque
        return SequencerStatus(self.phase, self.reason, self.affordance, self.plan, self.history, details)


def initial_state(t: float, q: np.ndarray | None) -> SequencerState:
    """The state at time t, before anything happened (q: the measured posture, None if not valid)."""
    return SequencerState(Phase.PLAN, t, q_hold=None if q is None else np.array(q), history=((t, "plan"),))


def is_valid_state(q: np.ndarray) -> bool:
    """Whether measured joint angles are a real state: all zeros, as a hardware driver reports them
    before the robot's first status, lie outside joint 4's limits."""
    q = np.asarray(q, dtype=float)
    return bool(((q >= panda.Q_MIN) & (q <= panda.Q_MAX)).all() and q.any())


_FREE_MOTION = (Phase.PREGRASP, Phase.APPROACH)  # the hand moves to the grasp, touching nothing


def step(
    state: SequencerState, m: Measurements, config: SequencerConfig, planner: Planner
) -> tuple[SequencerState, Command]:
    """The next state after measurements m, and the command to follow until the next step.

    planner is called at most once per episode (when perception should run)."""
    if state.phase in _FREE_MOTION and m.external_torque > state.approach_torque:
        state = replace(state, approach_torque=float(m.external_torque))
    handler = _HANDLERS.get(state.phase)
    if handler is not None:
        state = handler(state, m, config, planner)
    return state, command(state, config)


def command(s: SequencerState, config: SequencerConfig) -> Command:
    """What the arm and hand do in state s."""
    return Command(_arm_command(s, config), _hand_closed(s, config), config.grip_force)


# ---- transitions -------------------------------------------------------------------------------


def _enter(s: SequencerState, phase: Phase, t: float, **changes) -> SequencerState:
    return replace(s, phase=phase, phase_start=t, history=s.history + ((t, phase.value),), **changes)


def _fail(s: SequencerState, t: float, reason: str, X_WG: np.ndarray | None, **changes) -> SequencerState:
    return _enter(s, Phase.FAILED, t, reason=reason, X_WG_hold=X_WG, joint_motion=None, line=None, **changes)


def _motion_done(s: SequencerState, t: float, duration: float, config: SequencerConfig) -> bool:
    return t - s.phase_start >= duration + config.settle_time


def _update_plan(s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner) -> SequencerState:
    if s.q_hold is None:  # no valid measured state yet: wait, commanding no motion
        return replace(s, q_hold=m.q.copy()) if m.state_valid else s
    posture = None if c.perception_posture is None else np.asarray(c.perception_posture, dtype=float)
    if posture is None or np.max(np.abs(s.q_hold - posture)) <= c.perception_tolerance:
        return _perceive_and_plan(s, m.t, c, planner)
    try:
        motion = plan_joint_motion(JointState.at_rest(s.q_hold), posture, c.joint_limits())
    except (TrajectoryError, JointLimitError) as error:
        return _fail(s, m.t, f"perception posture: {error}", None)
    return _enter(s, Phase.PERCEIVE, m.t, joint_motion=motion)


def _update_perceive(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    if not _motion_done(s, m.t, s.joint_motion.duration, c):
        return s
    q_end, _, _ = s.joint_motion.sample(s.joint_motion.duration)
    return _perceive_and_plan(replace(s, q_hold=q_end, joint_motion=None), m.t, c, planner)


def _perceive_and_plan(s: SequencerState, t: float, c: SequencerConfig, planner: Planner) -> SequencerState:
    try:
        affordance, plan = planner()
    except PlanningError as failure:
        return _fail(replace(s, affordance=failure.affordance), t, failure.reason, None)
    goals = ([plan.q_via] if plan.q_via is not None else []) + [plan.q_pregrasp]
    try:
        motion = plan_joint_waypoints(JointState.at_rest(s.q_hold), goals, c.joint_limits())
    except (TrajectoryError, JointLimitError) as error:
        return _fail(replace(s, affordance=affordance, plan=plan), t, f"pre-grasp motion: {error}", None)
    return _enter(s, Phase.PREGRASP, t, affordance=affordance, plan=plan, joint_motion=motion)


def _update_pregrasp(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    if not _motion_done(s, m.t, s.joint_motion.duration, c):
        return s
    X_pre, X_grasp = s.plan.X_WG_pregrasp, s.plan.X_WG_grasp
    offset = X_grasp[:3, 3] - X_pre[:3, 3]
    try:
        line = plan_cartesian_line(X_pre, offset, float(np.linalg.norm(offset)), c.cartesian_limits())
    except TrajectoryError as error:
        return _fail(s, m.t, f"approach: {error}", X_pre)
    return _enter(s, Phase.APPROACH, m.t, line=line, X_WG_line_start=X_pre, joint_motion=None)


def _update_approach(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    if not _motion_done(s, m.t, s.line.duration, c):
        return s
    return _enter(s, Phase.CLOSE, m.t, line=None, X_WG_hold=s.plan.X_WG_grasp)


def _update_close(s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner) -> SequencerState:
    elapsed = m.t - s.phase_start
    if elapsed < c.close_min_time:
        return s
    if s.plan.contact == "push":
        if m.hand_width > c.closed_width and elapsed < c.close_timeout:
            return s
    else:
        holding = m.grasp_state > c.holding_threshold
        if not holding and elapsed < c.close_timeout:
            return s
        if not holding:
            return _fail(
                s,
                m.t,
                f"grasp missed: the hand closed to {1000 * m.hand_width:.1f} mm holding nothing",
                s.X_WG_hold,
            )
    p = m.X_WG[:3, 3].copy()
    d = s.affordance.direction_W
    R_WG = s.plan.X_WG_grasp[:3, :3].copy()
    gains = _post_contact_gains(d, c)
    touching = s.plan.contact == "grasp"
    lead = c.lead if touching else 0.0  # a push's setpoint starts at the hand and speeds up
    post_contact = PostContactState(
        d, d, p, m.t, p, p, 0.0, m.t, 0.0, 0.0, R_WG, gains, lead, touching, touching
    )
    return _enter(s, Phase.POST_CONTACT, m.t, post_contact=post_contact, X_WG_hold=None)


def _update_post_contact(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    pc = s.post_contact
    p = m.X_WG[:3, 3].copy()
    t = m.t
    # Progress is motion along the current direction (jitter across it is not progress).
    travelled = pc.travelled + max(0.0, float((p - pc.p_last) @ pc.direction_W))
    progress_time, progress_travelled = pc.progress_time, pc.progress_travelled
    if travelled - progress_travelled >= c.stall_distance:
        progress_time, progress_travelled = t, travelled
    direction, p_window, t_window = pc.direction_W, pc.p_window_start, pc.t_window_start
    gains, anchor = pc.gains, pc.anchor_W
    # A grasp holds the part throughout; a push touches it while the arm feels it. A window of a
    # push without a touch says nothing of the surface (the hand lost it: a drawer run on ahead, a
    # fingertip slid off its edge) and keeps the direction.
    feeling = s.plan.contact == "grasp" or m.external_torque >= c.contact_torque
    touched = pc.touched or feeling
    window_touched = pc.window_touched or feeling
    # The setpoint leads the hand's progress along the line by `lead`; until the first contact it
    # advances at most at max_speed (the impact), then the force bound alone limits the motion.
    s_hand = float((p - anchor) @ direction)
    lead = stalled_lead(c, t - progress_time)
    s_setpoint = s_hand + lead
    if not touched:
        s_setpoint = min(s_setpoint, pc.s_setpoint + c.max_speed * c.update_period)
    if touched and not pc.touched:  # the first touch: guided motion starts here
        p_window, t_window = p, t
    elif t - t_window >= c.direction_window:
        if window_touched and c.reestimate_direction:
            direction = _reestimate(direction, p - p_window, c)
        if direction is not pc.direction_W:  # the line restarts at the hand, the lead kept
            restart = p.copy()
            if c.turn_about_vertical:  # at the old line's height: the hand must not climb
                restart[2] = anchor[2] + s_hand * pc.direction_W[2]
            gains, anchor, s_setpoint = _post_contact_gains(direction, c), restart, s_setpoint - s_hand
        p_window, t_window, window_touched = p, t, False
    yaw = pc.yaw
    if c.follow_wrist:
        target = heading_change(pc.initial_direction_W, direction, c.min_horizontal_fraction)
        yaw += float(np.clip(target - yaw, -c.max_wrist_step, c.max_wrist_step))
    pc = replace(
        pc,
        direction_W=direction,
        p_window_start=p_window,
        t_window_start=t_window,
        p_last=p,
        anchor_W=anchor,
        travelled=travelled,
        progress_time=progress_time,
        progress_travelled=progress_travelled,
        yaw=yaw,
        gains=gains,
        s_setpoint=s_setpoint,
        touched=touched,
        window_touched=window_touched,
    )
    if s.plan.contact == "grasp" and m.hand_width < c.min_grasp_width:
        if lead <= c.lead:
            reason = f"lost the grasp after {travelled:.3f} m of post-contact motion"
            return _fail(replace(s, post_contact=pc), t, reason, m.X_WG.copy())
        # A stalled part pulled harder than the grasp holds (an end stop): it moves no further.
        reason = (
            f"post-contact motion stalled after {travelled:.3f} m "
            f"(the grasp slipped under a {lead:.3f} m lead)"
        )
    else:
        finished = travelled >= c.post_contact_distance
        if not (finished or t - progress_time >= c.stall_time):
            return replace(s, post_contact=pc)
        reason = "" if finished else f"post-contact motion stalled after {travelled:.3f} m"
    phase = Phase.RELEASE if c.release_after else Phase.DONE
    return _enter(s, phase, t, post_contact=pc, X_WG_hold=m.X_WG.copy(), reason=reason)


def stalled_lead(c: SequencerConfig, stalled_for: float) -> float:
    """The post-contact lead (m) after stalled_for s without stall_distance of progress."""
    return min(max(c.lead, c.max_lead), c.lead + c.stalled_lead_rate * max(stalled_for, 0.0))


def _update_release(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    elapsed = m.t - s.phase_start
    if elapsed < c.release_min_time or (m.hand_width < c.open_width and elapsed < c.release_timeout):
        return s
    X_WG = s.X_WG_hold
    try:
        line = plan_cartesian_line(X_WG, -X_WG[:3, 2], c.retreat_distance, c.cartesian_limits())
    except TrajectoryError as error:
        return _fail(s, m.t, f"retreat: {error}", X_WG)
    return _enter(s, Phase.RETREAT, m.t, line=line, X_WG_line_start=X_WG)


def _update_retreat(
    s: SequencerState, m: Measurements, c: SequencerConfig, planner: Planner
) -> SequencerState:
    if not _motion_done(s, m.t, s.line.duration, c):
        return s
    X_end = s.X_WG_line_start.copy()
    X_end[:3, 3] += s.line.distance * s.line.direction_W
    return _enter(s, Phase.DONE, m.t, line=None, X_WG_hold=X_end)


_HANDLERS = {
    Phase.PLAN: _update_plan,
    Phase.PERCEIVE: _update_perceive,
    Phase.PREGRASP: _update_pregrasp,
    Phase.APPROACH: _update_approach,
    Phase.CLOSE: _update_close,
    Phase.POST_CONTACT: _update_post_contact,
    Phase.RELEASE: _update_release,
    Phase.RETREAT: _update_retreat,
}


def _reestimate(direction_W: np.ndarray, motion_W: np.ndarray, c: SequencerConfig) -> np.ndarray:
    if not c.turn_about_vertical:
        return reestimate_direction(direction_W, motion_W, c)
    # Only the heading turns: re-estimate in the horizontal plane, keep the elevation.
    horizontal = np.array([direction_W[0], direction_W[1], 0.0])
    length = float(np.linalg.norm(horizontal))
    if length < c.min_horizontal_fraction:
        return direction_W  # too steep to have a heading
    heading = horizontal / length
    turned = reestimate_direction(heading, np.array([motion_W[0], motion_W[1], 0.0]), c)
    if turned is heading:
        return direction_W
    return np.array([length * turned[0], length * turned[1], direction_W[2]])


def reestimate_direction(
    direction_W: np.ndarray, motion_W: np.ndarray, config: SequencerConfig
) -> np.ndarray:
    """The direction after a window in which the hand moved by motion_W (m).

    A window with less than min_direction_motion of motion keeps the direction (slow motion is
    mostly the compliance's drift across it); a motion more than max_direction_change off the
    current direction is not taken (a joint turns the hand's path gradually, never reverses it).
    """
    distance = float(np.linalg.norm(motion_W))
    if distance < config.min_direction_motion:
        return direction_W
    candidate = motion_W / distance
    cosine = float(np.clip(candidate @ direction_W, -1.0, 1.0))
    if cosine < np.cos(config.max_direction_change):
        return direction_W
    # A joint turns the path by at most progress / radius: sliding across the direction (a
    # fingertip slipping along a surface) is not a turn.
    angle, limit = np.arccos(cosine), distance * cosine / config.min_turn_radius
    if angle <= limit:
        return candidate
    # Turn towards the motion by the most a joint can turn a path over this progress.
    across = candidate - cosine * direction_W
    across /= np.linalg.norm(across)
    return np.cos(limit) * direction_W + np.sin(limit) * across


def heading_change(initial_W: np.ndarray, current_W: np.ndarray, min_horizontal: float = 0.3) -> float:
    """Signed angle (rad) about world z from initial to current, in the horizontal plane; 0 when
    either is more vertical than min_horizontal (its horizontal part is shorter): no heading."""
    if np.hypot(*initial_W[:2]) < min_horizontal or np.hypot(*current_W[:2]) < min_horizontal:
        return 0.0
    a = np.arctan2(initial_W[1], initial_W[0])
    b = np.arctan2(current_W[1], current_W[0])
    return float((b - a + np.pi) % (2 * np.pi) - np.pi)


# ---- commands ----------------------------------------------------------------------------------


def _post_contact_gains(direction_W: np.ndarray, c: SequencerConfig) -> CartesianImpedanceGains:
    return CartesianImpedanceGains.for_pull(
        direction_W, c.stiffness_along, c.stiffness_across, c.stiffness_rotational
    )


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def post_contact_pose(pc: PostContactState) -> np.ndarray:
    """The post-contact setpoint: on the line at s_setpoint, the contact orientation turned by the
    wrist's yaw about world z."""
    X_WG = np.eye(4)
    X_WG[:3, :3] = _rotation_z(pc.yaw) @ pc.R_WG_contact
    X_WG[:3, 3] = pc.anchor_W + pc.s_setpoint * pc.direction_W
    return X_WG


def _arm_command(s: SequencerState, c: SequencerConfig) -> ArmCommand:
    posture = s.plan.q_grasp if s.plan is not None else s.q_hold
    if s.joint_motion is not None:
        return ArmCommand("joint", joint_motion=s.joint_motion, start_time=s.phase_start)
    if s.line is not None:
        return ArmCommand("cartesian", posture, X_WG=s.X_WG_line_start, line=s.line, start_time=s.phase_start)
    if s.phase == Phase.POST_CONTACT:
        pc = s.post_contact
        return ArmCommand("cartesian", posture, X_WG=post_contact_pose(pc), gains=pc.gains)
    if s.X_WG_hold is not None:
        return ArmCommand("cartesian", posture, X_WG=s.X_WG_hold)
    if s.q_hold is None:
        return ArmCommand("damp")  # no valid measured state yet: command no motion
    return ArmCommand("joint", s.q_hold)


def _hand_closed(s: SequencerState, c: SequencerConfig) -> bool:
    if s.phase in (Phase.CLOSE, Phase.POST_CONTACT):
        return True
    # A pickup keeps holding what it lifted.
    return s.finished and not c.release_after and s.post_contact is not None and s.plan.contact == "grasp"
