"""The episode's state machine: plan -> pre-grasp -> approach -> close -> post-contact -> release -> retreat.

The sequencer turns an affordance and a grasp plan into impedance setpoints and hand commands. It
asks for the plan (and so, upstream, for perception and the camera images) once, when the episode
starts; everything after that is driven by the measured joint state and hand width.

Post-contact motion follows the object's own joint: the pull direction is re-estimated from the hand's
measured motion every `direction_window` seconds, the impedance is stiff along it and soft across it,
and the wrist turns with the direction's heading (so a door's handle is followed along its arc).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State
from scipy.spatial.transform import Rotation

from ram_drake import panda
from ram_drake.control.grasp_planner import GraspPlan, WorldAffordance, empty_grasp_plan
from ram_drake.control.impedance import CartesianImpedanceGains
from ram_drake.control.trajectory import (
    CartesianLimits,
    JointLimits,
    JointState,
    TrajectoryError,
    plan_cartesian_line,
    plan_joint_motion,
)
from ram_drake.systems.controller import ImpedanceSetpoint
from ram_drake.systems.plant_context import declare_plant_context_cache


class Phase(enum.Enum):
    PLAN = "plan"
    PREGRASP = "pregrasp"
    APPROACH = "approach"
    CLOSE = "close"
    POST_CONTACT = "post_contact"
    RELEASE = "release"
    RETREAT = "retreat"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class SequencerConfig:
    update_period: float = 0.01  # s, phase logic and post-contact re-estimation
    settle_time: float = 0.2  # s, wait after each planned motion before the next phase
    post_contact_distance: float = 0.25  # m, path length moved along the affordance after grasping
    release_after: bool = True  # open the hand and retreat after the post-contact motion (not for pickup)
    grip_force: float = 40.0  # N per finger
    close_timeout: float = 1.0  # s
    min_grasp_width: float = 0.002  # m, narrower: the fingers closed on nothing
    pull_lead: float = 0.05  # m, the setpoint leads the hand by this much along the direction
    pull_stiffness_along: float = 600.0  # N/m
    pull_stiffness_across: float = 100.0  # N/m: soft, so the object's joint guides the hand
    direction_window: float = 0.05  # s, the pull direction is re-estimated this often
    min_direction_motion: float = 0.003  # m of motion in a window needed to re-estimate
    max_direction_change: float = np.deg2rad(45.0)  # rad, the most one re-estimate may turn it
    follow_wrist: bool = True  # turn the hand about world z with the pull direction's heading
    max_wrist_step: float = 0.05  # rad per update
    stall_time: float = 1.5  # s without stall_distance of progress ends the post-contact motion
    stall_distance: float = 0.005  # m
    retreat_distance: float = 0.10  # m back along the approach axis
    joint_velocity_scale: float = 0.5
    joint_acceleration_scale: float = 0.3
    cartesian_velocity_scale: float = 0.1
    cartesian_acceleration_scale: float = 0.1


@dataclass(frozen=True)
class PullState:
    direction_W: np.ndarray  # current unit pull direction
    initial_direction_W: np.ndarray
    p_window_start: np.ndarray  # TCP position at the start of the current direction window
    t_window_start: float
    p_last: np.ndarray
    travelled: float  # m of path so far
    progress_time: float  # last time stall_distance of progress was made
    progress_travelled: float
    yaw: float  # rad turned about world z so far
    R_WG_grasp: np.ndarray


class Shared:
    """Holds an immutable object that Drake must not deep-copy when it clones the state.

    ruckig's Trajectory cannot be pickled or deep-copied, and planned trajectories never change
    after planning, so every copy of the state may share them.
    """

    def __init__(self, value):
        self.value = value

    def __deepcopy__(self, memo) -> Shared:
        return self


@dataclass(frozen=True)
class SequencerState:
    phase: Phase
    phase_start: float
    q_hold: np.ndarray | None  # the posture held while planning; None until a valid state arrives
    X_WG_hold: np.ndarray | None = None
    plan: GraspPlan | None = None
    affordance: WorldAffordance | None = None
    joint_motion: Shared | None = None  # of a JointTrajectory
    line: Shared | None = None  # of a CartesianLineTrajectory
    pull: PullState | None = None
    reason: str = ""
    history: tuple[tuple[float, str], ...] = ()  # (time, phase) at each phase change


@dataclass(frozen=True)
class SequencerStatus:
    """What the sequencer reports: its phase, and when finished whether it completed or failed why."""

    phase: Phase
    reason: str
    affordance: WorldAffordance | None
    plan: GraspPlan | None
    history: tuple[tuple[float, str], ...]

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED)


class Sequencer(LeafSystem):
    """The episode's state machine, driving the impedance controller and the hand.

    .. pydrake_system::

        name: Sequencer
        input_ports:
        - panda.state_estimated
        - hand.state_measured
        - hand.grasp_state
        - affordance
        - grasp_plan
        output_ports:
        - setpoint
        - hand.position_commanded
        - hand.force_limit
        - status

    affordance (WorldAffordance) and grasp_plan (GraspPlan) are evaluated once, in the PLAN phase;
    an exception raised while computing them ends the episode as FAILED with its message.
    """

    def __init__(self, controller_plant: MultibodyPlant, config: SequencerConfig | None = None):
        super().__init__()
        self._plant = controller_plant
        self._config = config or SequencerConfig()
        self._tcp = controller_plant.GetFrameByName("panda_tcp")
        n = panda.NUM_JOINTS
        self._arm_state = self.DeclareVectorInputPort("panda.state_estimated", 2 * n)
        self._hand_state = self.DeclareVectorInputPort("hand.state_measured", 2)
        self._grasp_state = self.DeclareVectorInputPort("hand.grasp_state", 1)
        self._affordance = self.DeclareAbstractInputPort(
            "affordance", AbstractValue.Make(WorldAffordance(np.zeros(3), np.array([1.0, 0, 0])))
        )
        self._grasp_plan = self.DeclareAbstractInputPort("grasp_plan", AbstractValue.Make(empty_grasp_plan()))
        self._plant_context = declare_plant_context_cache(self, controller_plant, self._arm_state)
        self._state_index = self.DeclareAbstractState(
            AbstractValue.Make(SequencerState(Phase.PLAN, 0.0, panda.Q_HOME))
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._config.update_period, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "setpoint",
            lambda: AbstractValue.Make(ImpedanceSetpoint.hold(panda.Q_HOME)),
            self._CalcSetpoint,
            {self.all_state_ticket(), self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "hand.position_commanded", 1, self._CalcHandPosition, {self.all_state_ticket()}
        )
        self.DeclareVectorOutputPort("hand.force_limit", 1, self._CalcHandForce, {self.all_state_ticket()})
        self.DeclareAbstractOutputPort(
            "status",
            lambda: AbstractValue.Make(_status(SequencerState(Phase.PLAN, 0.0, panda.Q_HOME))),
            self._CalcStatus,
            {self.all_state_ticket()},
        )
        self._joint_limits = JointLimits.panda(
            velocity_scale=self._config.joint_velocity_scale,
            acceleration_scale=self._config.joint_acceleration_scale,
            jerk_scale=self._config.joint_acceleration_scale,
        )
        self._cartesian_limits = CartesianLimits.panda(
            velocity_scale=self._config.cartesian_velocity_scale,
            acceleration_scale=self._config.cartesian_acceleration_scale,
            jerk_scale=self._config.cartesian_acceleration_scale,
        )

    # ---- state updates -------------------------------------------------------------------------

    def _state(self, context: Context) -> SequencerState:
        return context.get_abstract_state(self._state_index).get_value()

    def _Initialize(self, context: Context, state: State) -> None:
        t = context.get_time()
        self._store(
            state, SequencerState(Phase.PLAN, t, self._measured_posture(context), history=((t, "plan"),))
        )

    def _measured_posture(self, context: Context) -> np.ndarray | None:
        """The measured joint angles, or None while they are not a real state (a hardware driver
        reports zeros until the robot's first status arrives; zeros lie outside joint 4's limits)."""
        q = self._arm_state.Eval(context)[: panda.NUM_JOINTS].copy()
        inside = np.all(q >= panda.Q_MIN) and np.all(q <= panda.Q_MAX)
        return q if inside and np.any(q != 0.0) else None

    def _store(self, state: State, value: SequencerState) -> None:
        state.get_mutable_abstract_state(self._state_index).set_value(value)

    def _tcp_pose(self, context: Context) -> np.ndarray:
        return self._tcp.CalcPoseInWorld(self._plant_context.Eval(context)).GetAsMatrix4()

    def _enter(self, s: SequencerState, phase: Phase, t: float, **changes) -> SequencerState:
        return replace(s, phase=phase, phase_start=t, history=s.history + ((t, phase.value),), **changes)

    def _Update(self, context: Context, state: State) -> None:
        s = self._state(context)
        t = context.get_time()
        handler = {
            Phase.PLAN: self._update_plan,
            Phase.PREGRASP: self._update_pregrasp,
            Phase.APPROACH: self._update_approach,
            Phase.CLOSE: self._update_close,
            Phase.POST_CONTACT: self._update_post_contact,
            Phase.RELEASE: self._update_release,
            Phase.RETREAT: self._update_retreat,
        }.get(s.phase)
        if handler is not None:
            self._store(state, handler(context, s, t))

    def _fail(self, s: SequencerState, t: float, reason: str, X_WG: np.ndarray | None) -> SequencerState:
        return self._enter(s, Phase.FAILED, t, reason=reason, X_WG_hold=X_WG, joint_motion=None, line=None)

    def _update_plan(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        if s.q_hold is None:  # no valid measured state yet: wait, commanding no motion
            return replace(s, q_hold=self._measured_posture(context))
        try:
            affordance = self._affordance.Eval(context)
        except Exception as error:  # noqa: BLE001 -- any perception failure ends the episode
            return self._fail(s, t, f"perception: {type(error).__name__}: {error}", None)
        try:
            plan = self._grasp_plan.Eval(context)
            motion = plan_joint_motion(JointState.at_rest(s.q_hold), plan.q_pregrasp, self._joint_limits)
        except Exception as error:  # noqa: BLE001 -- any planning failure ends the episode
            return self._fail(replace(s, affordance=affordance), t, f"{type(error).__name__}: {error}", None)
        return self._enter(
            s, Phase.PREGRASP, t, affordance=affordance, plan=plan, joint_motion=Shared(motion)
        )

    def _update_pregrasp(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        if t - s.phase_start < s.joint_motion.value.duration + self._config.settle_time:
            return s
        plan = s.plan
        try:
            line = plan_cartesian_line(
                plan.X_WG_pregrasp,
                plan.X_WG_grasp[:3, 3] - plan.X_WG_pregrasp[:3, 3],
                float(np.linalg.norm(plan.X_WG_grasp[:3, 3] - plan.X_WG_pregrasp[:3, 3])),
                self._cartesian_limits,
            )
        except TrajectoryError as error:
            return self._fail(s, t, f"approach: {error}", plan.X_WG_pregrasp)
        return self._enter(s, Phase.APPROACH, t, line=Shared(line), joint_motion=None)

    def _update_approach(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        if t - s.phase_start < s.line.value.duration + self._config.settle_time:
            return s
        return self._enter(s, Phase.CLOSE, t, line=None, X_WG_hold=s.plan.X_WG_grasp)

    def _update_close(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        width, _ = self._hand_state.Eval(context)
        holding = self._grasp_state.Eval(context)[0] > 0.5
        elapsed = t - s.phase_start
        if elapsed < 0.2 or (not holding and elapsed < self._config.close_timeout):
            return s
        if not holding:
            return self._fail(
                s, t, f"grasp missed: the hand closed to {1000 * width:.1f} mm holding nothing", s.X_WG_hold
            )
        X_WG = self._tcp_pose(context)
        p = X_WG[:3, 3]
        direction = s.affordance.direction_W
        pull = PullState(direction, direction, p, t, p, 0.0, t, 0.0, 0.0, s.plan.X_WG_grasp[:3, :3])
        return self._enter(s, Phase.POST_CONTACT, t, pull=pull, X_WG_hold=None)

    def _update_post_contact(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        c = self._config
        pull = s.pull
        p = self._tcp_pose(context)[:3, 3]
        # Progress is motion along the current direction (jitter across it is not progress).
        travelled = pull.travelled + max(0.0, float((p - pull.p_last) @ pull.direction_W))
        direction, p_window, t_window = pull.direction_W, pull.p_window_start, pull.t_window_start
        if t - t_window >= c.direction_window:
            # Re-estimate from the last window's motion when the hand really moved (slower motion is
            # mostly the compliance's drift across the pull). A joint turns the hand's path gradually
            # and never reverses it: a motion far off the current direction is not taken.
            motion = p - p_window
            if np.linalg.norm(motion) >= c.min_direction_motion:
                candidate = motion / np.linalg.norm(motion)
                if candidate @ direction >= np.cos(c.max_direction_change):
                    direction = candidate
            p_window, t_window = p, t
        yaw = pull.yaw
        if c.follow_wrist:
            yaw_target = _heading_change(pull.initial_direction_W, direction)
            yaw += float(np.clip(yaw_target - yaw, -c.max_wrist_step, c.max_wrist_step))
        progress_time, progress_travelled = pull.progress_time, pull.progress_travelled
        if travelled - progress_travelled >= c.stall_distance:
            progress_time, progress_travelled = t, travelled
        pull = replace(
            pull,
            direction_W=direction,
            p_window_start=p_window,
            t_window_start=t_window,
            p_last=p,
            travelled=travelled,
            progress_time=progress_time,
            progress_travelled=progress_travelled,
            yaw=yaw,
        )
        width, _ = self._hand_state.Eval(context)
        if width < c.min_grasp_width:
            return self._fail(
                replace(s, pull=pull),
                t,
                f"lost the grasp after {travelled:.3f} m of post-contact motion",
                self._tcp_pose(context),
            )
        finished = travelled >= c.post_contact_distance
        stalled = t - progress_time >= c.stall_time
        if not (finished or stalled):
            return replace(s, pull=pull)
        X_WG = self._tcp_pose(context)
        reason = "" if finished else f"post-contact motion stalled after {travelled:.3f} m"
        if not c.release_after:
            return self._enter(s, Phase.DONE, t, pull=pull, X_WG_hold=X_WG, reason=reason)
        return self._enter(s, Phase.RELEASE, t, pull=pull, X_WG_hold=X_WG, reason=reason)

    def _update_release(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        width, _ = self._hand_state.Eval(context)
        if t - s.phase_start < 0.3 or (width < 0.07 and t - s.phase_start < 1.0):
            return s
        X_WG = s.X_WG_hold
        line = plan_cartesian_line(X_WG, -X_WG[:3, 2], self._config.retreat_distance, self._cartesian_limits)
        return self._enter(s, Phase.RETREAT, t, line=Shared(line))

    def _update_retreat(self, context: Context, s: SequencerState, t: float) -> SequencerState:
        if t - s.phase_start < s.line.value.duration + self._config.settle_time:
            return s
        X_end, _ = s.line.value.sample(s.line.value.duration)
        return self._enter(s, Phase.DONE, t, line=None, X_WG_hold=X_end)

    # ---- outputs ---------------------------------------------------------------------------------

    def _CalcSetpoint(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self.setpoint(self._state(context), context.get_time()))

    def setpoint(self, s: SequencerState, t: float) -> ImpedanceSetpoint:
        """The controller setpoint of state s at time t."""
        posture = s.plan.q_grasp if s.plan is not None else s.q_hold
        if posture is None:
            return ImpedanceSetpoint.damp()
        if s.phase == Phase.PREGRASP:
            q, dq, _ = s.joint_motion.value.sample(t - s.phase_start)
            return ImpedanceSetpoint("joint", q, dq)
        if s.line is not None:
            X_WG, V_WG = s.line.value.sample(t - s.phase_start)
            return ImpedanceSetpoint("cartesian", posture, X_WG_desired=X_WG, V_WG_desired=V_WG)
        if s.phase == Phase.POST_CONTACT:
            pull = s.pull
            X_WG = np.eye(4)
            X_WG[:3, :3] = Rotation.from_rotvec([0.0, 0.0, pull.yaw]).as_matrix() @ pull.R_WG_grasp
            X_WG[:3, 3] = pull.p_last + self._config.pull_lead * pull.direction_W
            gains = CartesianImpedanceGains.for_pull(
                pull.direction_W, self._config.pull_stiffness_along, self._config.pull_stiffness_across
            )
            return ImpedanceSetpoint("cartesian", posture, X_WG_desired=X_WG, cartesian_gains=gains)
        if s.X_WG_hold is not None:
            return ImpedanceSetpoint("cartesian", posture, X_WG_desired=s.X_WG_hold)
        if s.q_hold is None:
            return ImpedanceSetpoint.damp()  # no valid measured state yet: command no motion
        return ImpedanceSetpoint.hold(s.q_hold)

    def _hand_closed(self, s: SequencerState) -> bool:
        if s.phase in (Phase.CLOSE, Phase.POST_CONTACT):
            return True
        return s.phase in (Phase.DONE, Phase.FAILED) and not self._config.release_after and s.pull is not None

    def _CalcHandPosition(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([0.0 if self._hand_closed(self._state(context)) else panda.HAND_OPENING_MAX])

    def _CalcHandForce(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._config.grip_force])

    def _CalcStatus(self, context: Context, value: AbstractValue) -> None:
        value.set_value(_status(self._state(context)))


def _status(s: SequencerState) -> SequencerStatus:
    return SequencerStatus(s.phase, s.reason, s.affordance, s.plan, s.history)


def _heading_change(initial_W: np.ndarray, current_W: np.ndarray) -> float:
    """Signed angle (rad) about world z from initial to current, in the horizontal plane."""
    a = np.arctan2(initial_W[1], initial_W[0])
    b = np.arctan2(current_W[1], current_W[0])
    if np.hypot(*initial_W[:2]) < 0.3 or np.hypot(*current_W[:2]) < 0.3:
        return 0.0  # mostly vertical motion: no meaningful heading
    return float((b - a + np.pi) % (2 * np.pi) - np.pi)
