"""A rehearsal on the real robot's drivers: joint motions there and back through the station's ports
and the impedance controller, in real time (`ram-drake hardware rehearse` runs it on the stand-in)."""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem, State
from pydrake.systems.primitives import ConstantVectorSource

from ram_drake import panda
from ram_drake.control.trajectory import JointLimits, JointState, plan_joint_motion
from ram_drake.messages import ImpedanceSetpoint
from ram_drake.station.hardware import close_hardware_drivers, pace_in_real_time
from ram_drake.station.scenario import Scenario
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.controller import ImpedanceController

DWELL = 1.0  # s at each goal before the next motion
LIMITS = dict(velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.3)


class _Plan:
    """The planned motions, kept as abstract state: never changed in place, so copies share it
    (ruckig trajectories cannot be deep-copied)."""

    def __init__(self, motions: list):
        self.value = motions

    def __deepcopy__(self, memo) -> _Plan:
        return self


class JointMotionSetpoints(LeafSystem):
    """Setpoints for ruckig joint motions through `goals` (DWELL at each) and, with return_to_start,
    back to where the arm was; planned from the measured state at the first update (commands seeded
    from the measured state, never from a guess).

    .. pydrake_system::

        name: JointMotionSetpoints
        input_ports:
        - panda.state_estimated
        output_ports:
        - setpoint
    """

    def __init__(self, goals: list[np.ndarray], return_to_start: bool = False):
        super().__init__()
        self._goals = [np.asarray(goal, dtype=float) for goal in goals]
        self._return = return_to_start
        self._state_port = self.DeclareVectorInputPort("panda.state_estimated", 2 * panda.NUM_JOINTS)
        self._plan = self.DeclareAbstractState(AbstractValue.Make(_Plan([])))
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.01, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "setpoint",
            lambda: AbstractValue.Make(ImpedanceSetpoint.damp()),
            self._Calc,
            {self.all_state_ticket()},
        )

    def _Update(self, context: Context, state: State) -> None:
        if context.get_abstract_state(self._plan).get_value().value:
            return
        q = self._state_port.Eval(context)[: panda.NUM_JOINTS]
        limits = JointLimits.panda(**LIMITS)
        plan, t, start = [], context.get_time(), q
        for goal in self._goals + ([q.copy()] if self._return else []):
            motion = plan_joint_motion(JointState.at_rest(start), goal, limits)
            plan.append((t, motion))
            t, start = t + motion.duration + DWELL, goal
        state.get_mutable_abstract_state(self._plan).set_value(_Plan(plan))

    def _Calc(self, context: Context, value: AbstractValue) -> None:
        plan = context.get_abstract_state(self._plan).get_value().value
        if not plan:
            value.set_value(ImpedanceSetpoint.damp())
            return
        t = context.get_time()
        start, motion = next(((s, m) for s, m in reversed(plan) if t >= s), plan[0])
        q, dq, _ = motion.sample(min(max(t - start, 0.0), motion.duration))
        value.set_value(ImpedanceSetpoint("joint", q, dq))


def rehearse(scenario: Scenario, goal: list[float], tolerance: float = 0.02) -> dict:
    """Move from the measured pose to `goal` and back; the largest joint errors at both ends (rad)."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    controller = builder.AddNamedSystem(
        "controller", ImpedanceController(MakeArmControllerPlant(scenario), scenario.controller)
    )
    setpoints = builder.AddNamedSystem(
        "setpoints", JointMotionSetpoints([np.asarray(goal)], return_to_start=True)
    )
    state = station.GetOutputPort("panda.state_estimated")
    builder.Connect(state, setpoints.get_input_port())
    builder.Connect(state, controller.GetInputPort("panda.state_estimated"))
    builder.Connect(setpoints.get_output_port(), controller.GetInputPort("setpoint"))
    builder.Connect(
        controller.GetOutputPort("panda.torque_commanded"), station.GetInputPort("panda.torque_commanded")
    )
    for port, value in (("hand.position_commanded", [panda.HAND_OPENING_MAX]), ("hand.force_limit", [20.0])):
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(value)).get_output_port(), station.GetInputPort(port)
        )
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    pace_in_real_time(simulator)
    context = station.GetMyContextFromRoot(simulator.get_mutable_context())
    measured = station.GetOutputPort("panda.position_measured")
    try:
        simulator.Initialize()  # connects
        simulator.ResetStatistics()  # real time starts now, not before the connection
        started = time.monotonic()
        home = measured.Eval(context).copy()
        limits = JointLimits.panda(**LIMITS)
        out = plan_joint_motion(JointState.at_rest(home), np.asarray(goal), limits).duration
        back = plan_joint_motion(JointState.at_rest(np.asarray(goal)), home, limits).duration
        simulator.AdvanceTo(out + 0.8 * DWELL)
        at_goal = measured.Eval(context).copy()
        simulator.AdvanceTo(out + DWELL + back + 0.8 * DWELL)
        at_home = measured.Eval(context).copy()
        realtime_factor = simulator.get_context().get_time() / (time.monotonic() - started)
    finally:
        close_hardware_drivers(station)
    error_goal = float(np.abs(at_goal - goal).max())
    error_home = float(np.abs(at_home - home).max())
    return {
        "ok": error_goal < tolerance and error_home < tolerance,
        "error_at_goal_rad": error_goal,
        "error_at_home_rad": error_home,
        "realtime_factor": realtime_factor,
    }
