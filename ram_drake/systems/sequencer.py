"""The episode's state machine (ram_drake.control.sequencing) as a Drake LeafSystem.

The system only adapts ports to the pure transition function: every update_period it reads the
measured joint state, the TCP pose computed from it and the hand's width and grasp state, calls
`step`, and keeps the new state and command in its abstract state. Outputs read the stored command:
the setpoint (sampled at the context's time when the command follows a trajectory, so the
controller gets a smooth target every control tick), the hand's width and force.

The affordance and grasp_plan inputs are evaluated once, when the state machine asks for them
(after the perception posture is reached); the project's typed perception and planning errors end
the episode as FAILED with their message, any other exception propagates (a programming error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ram_drake import panda
from ram_drake.control.grasp_planner import GraspPlanningError
from ram_drake.control.ik import IKError
from ram_drake.control.push_planner import PushPlanningError
from ram_drake.control.sequencing import (
    Command,
    Measurements,
    PlanningError,
    SequencerConfig,
    SequencerState,
    command,
    initial_state,
    is_valid_state,
    step,
)
from ram_drake.control.trajectory import JointLimitError, TrajectoryError
from ram_drake.geometry import GeometryError
from ram_drake.messages import GraspPlan, ImpedanceSetpoint, WorldAffordance, empty_grasp_plan
from ram_drake.perception.errors import PerceptionError
from ram_drake.systems.plant_context import declare_plant_context_cache

# The typed errors that mean "no affordance" or "no plan" for this episode (not a bug).
PERCEPTION_ERRORS = (PerceptionError, GeometryError)
PLANNING_ERRORS = (GraspPlanningError, PushPlanningError, IKError, TrajectoryError, JointLimitError)


@dataclass(frozen=True)
class _Stored:
    """The abstract state: the machine's state, its command, and the command's setpoint when it is
    constant (built once per step instead of once per control tick)."""

    state: SequencerState
    command: Command
    setpoint: ImpedanceSetpoint | None

    def __deepcopy__(self, memo) -> _Stored:
        return self  # immutable; the trajectories inside cannot be copied


def _setpoint(arm, t: float) -> ImpedanceSetpoint:
    q, dq, X_WG, V_WG = arm.sample(t)
    if arm.mode == "damp":
        return ImpedanceSetpoint.damp()
    if arm.mode == "joint":
        return ImpedanceSetpoint("joint", q, np.zeros(panda.NUM_JOINTS) if dq is None else dq)
    return ImpedanceSetpoint("cartesian", q, X_WG_desired=X_WG, V_WG_desired=V_WG, cartesian_gains=arm.gains)


def _stored(state: SequencerState, cmd: Command) -> _Stored:
    return _Stored(state, cmd, None if cmd.arm.time_varying else _setpoint(cmd.arm, 0.0))


class Sequencer(LeafSystem):
    """The episode's state machine, driving the impedance controller and the hand.

    .. pydrake_system::

        name: Sequencer
        input_ports:
        - panda.state_estimated
        - hand.state_measured
        - hand.grasp_state
        - panda.torque_external
        - affordance
        - grasp_plan
        output_ports:
        - setpoint
        - hand.position_commanded
        - hand.force_limit
        - status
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
        self._external_torque = self.DeclareVectorInputPort("panda.torque_external", n)
        self._affordance = self.DeclareAbstractInputPort(
            "affordance", AbstractValue.Make(WorldAffordance(np.zeros(3), np.array([1.0, 0, 0])))
        )
        self._grasp_plan = self.DeclareAbstractInputPort("grasp_plan", AbstractValue.Make(empty_grasp_plan()))
        self._plant_context = declare_plant_context_cache(self, controller_plant, self._arm_state)
        start = initial_state(0.0, panda.Q_HOME)
        self._state_index = self.DeclareAbstractState(
            AbstractValue.Make(_stored(start, command(start, self._config)))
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
            lambda: AbstractValue.Make(start.status()),
            self._CalcStatus,
            {self.all_state_ticket()},
        )

    @property
    def config(self) -> SequencerConfig:
        return self._config

    def _stored_value(self, context: Context) -> _Stored:
        return context.get_abstract_state(self._state_index).get_value()

    def _store(self, state: State, value: SequencerState, cmd: Command) -> None:
        state.get_mutable_abstract_state(self._state_index).set_value(_stored(value, cmd))

    def _Initialize(self, context: Context, state: State) -> None:
        q = self._arm_state.Eval(context)[: panda.NUM_JOINTS]
        start = initial_state(context.get_time(), q if is_valid_state(q) else None)
        self._store(state, start, command(start, self._config))

    def _measurements(self, context: Context) -> Measurements:
        q = self._arm_state.Eval(context)[: panda.NUM_JOINTS].copy()
        X_WG = self._tcp.CalcPoseInWorld(self._plant_context.Eval(context)).GetAsMatrix4()
        return Measurements(
            context.get_time(),
            q,
            X_WG,
            float(self._hand_state.Eval(context)[0]),
            float(self._grasp_state.Eval(context)[0]),
            is_valid_state(q),
            float(np.max(np.abs(self._external_torque.Eval(context)))),
        )

    def _request_plan(self, context: Context) -> tuple[WorldAffordance, GraspPlan]:
        """The affordance and the plan from the input ports; typed failures become PlanningError."""
        try:
            affordance = self._affordance.Eval(context)
        except PERCEPTION_ERRORS as error:
            raise PlanningError(f"perception: {type(error).__name__}: {error}") from error
        try:
            plan = self._grasp_plan.Eval(context)
        except PLANNING_ERRORS as error:
            raise PlanningError(f"{type(error).__name__}: {error}", affordance) from error
        return affordance, plan

    def _Update(self, context: Context, state: State) -> None:
        stored = self._stored_value(context)
        if stored.state.finished:
            return
        new, cmd = step(
            stored.state, self._measurements(context), self._config, lambda: self._request_plan(context)
        )
        if new is not stored.state:
            self._store(state, new, cmd)

    # ---- outputs ---------------------------------------------------------------------------------

    def _CalcSetpoint(self, context: Context, value: AbstractValue) -> None:
        stored = self._stored_value(context)
        value.set_value(stored.setpoint or _setpoint(stored.command.arm, context.get_time()))

    def _CalcHandPosition(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._stored_value(context).command.hand_width])

    def _CalcHandForce(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([self._stored_value(context).command.grip_force])

    def _CalcStatus(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._stored_value(context).state.status())
