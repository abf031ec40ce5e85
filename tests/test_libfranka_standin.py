"""The libfranka drivers against the stand-in robot (franka-sim over the real protocol on 127.0.0.1).

Each test starts its own stand-in (port 1337: tests run one after another) and tears it down,
closing every libfranka client first (an open Robot blocks the next connection). The diagrams run
in real time, through the station's ports and the project's impedance controller.
"""

from __future__ import annotations

import faulthandler
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, ConstantValueSource, ConstantVectorSource

from ram_drake import panda
from ram_drake.control.trajectory import JointLimits, JointState, plan_joint_motion
from ram_drake.station.hardware import close_hardware_drivers
from ram_drake.station.scenario import load_scenario
from ram_drake.station.standin import StandinRobot
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.controller import ImpedanceController, ImpedanceSetpoint
from ram_drake.systems.sequencer import Shared

SCENARIOS = Path(__file__).resolve().parents[1] / "diagrams" / "hardware_libfranka.yaml"
# This machine's cores are shared: allow the diagram pauses of a loaded machine (the defaults, 0.1 s,
# are for a dedicated robot computer). The watchdog tests set their own limits.
TOLERANT = "{arm: !PandaLibfrankaDriver {robot_ip: 127.0.0.1, state_timeout: 0.5, command_timeout: 0.5}}"
TEST_TIMEOUT = 150.0  # s: a hung test ends the run with tracebacks instead of hanging CI


@pytest.fixture
def standin(tmp_path):
    faulthandler.dump_traceback_later(TEST_TIMEOUT, exit=True)
    robot = StandinRobot(record_torques=tmp_path / "torques.npy", log_path=tmp_path / "franka-sim.log")
    robot.start()
    yield robot
    robot.stop()
    faulthandler.cancel_dump_traceback_later()


DWELL = 1.0  # s at each goal before the next motion


class JointMotionSetpoints(LeafSystem):
    """Setpoints for ruckig joint motions through `goals` (DWELL at each), planned from the measured
    state on the first update (commands seeded from the measured state, never from a guess)."""

    def __init__(self, goals: list[np.ndarray]):
        super().__init__()
        self._goals = goals
        self._state_port = self.DeclareVectorInputPort("panda.state_estimated", 2 * panda.NUM_JOINTS)
        self._plan = self.DeclareAbstractState(AbstractValue.Make(Shared([])))
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.01, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "setpoint",
            lambda: AbstractValue.Make(ImpedanceSetpoint.damp()),
            self._Calc,
            {self.all_state_ticket()},
        )

    def _Update(self, context, state) -> None:
        if context.get_abstract_state(self._plan).get_value().value:
            return
        q = self._state_port.Eval(context)[: panda.NUM_JOINTS]
        limits = JointLimits.panda(velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.3)
        plan, t, start = [], context.get_time(), q
        for goal in self._goals:
            motion = plan_joint_motion(JointState.at_rest(start), goal, limits)
            plan.append((t, motion))
            t, start = t + motion.duration + DWELL, goal
        state.get_mutable_abstract_state(self._plan).set_value(Shared(plan))

    def _Calc(self, context, value) -> None:
        plan = context.get_abstract_state(self._plan).get_value().value
        if not plan:
            value.set_value(ImpedanceSetpoint.damp())
            return
        t = context.get_time()
        start, motion = next(((s, m) for s, m in reversed(plan) if t >= s), plan[0])
        q, dq, _ = motion.sample(min(max(t - start, 0.0), motion.duration))
        value.set_value(ImpedanceSetpoint("joint", q, dq))


def build(scenario_text: str, setpoints, torque_offset=None, hand_width=panda.HAND_OPENING_MAX):
    """Station (libfranka drivers) + the project's impedance controller + a setpoint source (a system
    with a `setpoint` output, or a ConstantValueSource of an ImpedanceSetpoint)."""
    scenario = load_scenario(SCENARIOS, "Rehearsal", scenario_text)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    plant = MakeArmControllerPlant(scenario)
    controller = builder.AddNamedSystem("controller", ImpedanceController(plant, scenario.controller))
    source = builder.AddNamedSystem("setpoints", setpoints)
    port = source.GetOutputPort("setpoint") if source.HasOutputPort("setpoint") else source.get_output_port()
    builder.Connect(port, controller.GetInputPort("setpoint"))
    if source.HasInputPort("panda.state_estimated"):
        builder.Connect(
            station.GetOutputPort("panda.state_estimated"), source.GetInputPort("panda.state_estimated")
        )
    builder.Connect(
        station.GetOutputPort("panda.state_estimated"), controller.GetInputPort("panda.state_estimated")
    )
    torque = controller.GetOutputPort("panda.torque_commanded")
    if torque_offset is not None:
        adder = builder.AddSystem(Adder(2, panda.NUM_JOINTS))
        offset = builder.AddSystem(ConstantVectorSource(torque_offset))
        builder.Connect(torque, adder.get_input_port(0))
        builder.Connect(offset.get_output_port(), adder.get_input_port(1))
        torque = adder.get_output_port()
    builder.Connect(torque, station.GetInputPort("panda.torque_commanded"))
    for port, value in (("hand.position_commanded", [hand_width]), ("hand.force_limit", [20.0])):
        constant = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(constant.get_output_port(), station.GetInputPort(port))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    return simulator, station


def initialize(simulator) -> None:
    """Connect (the drivers' initialisation) and start the real-time clock only then, so the diagram
    does not race to catch up the connection's wall time."""
    simulator.Initialize()
    simulator.ResetStatistics()


def measured(simulator, station, port="panda.position_measured") -> np.ndarray:
    return station.GetOutputPort(port).Eval(station.GetMyContextFromRoot(simulator.get_context())).copy()


def test_joint_space_move_to_a_goal_and_back(standin):
    goal = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    home = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])  # the stand-in's start
    simulator, station = build(TOLERANT, JointMotionSetpoints([goal, home]))
    try:
        initialize(simulator)
        start = measured(simulator, station)
        assert np.abs(start - home).max() < 0.05  # a real measured state, not zeros
        limits = JointLimits.panda(velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.3)
        out = plan_joint_motion(JointState.at_rest(start), goal, limits).duration
        back = plan_joint_motion(JointState.at_rest(goal), home, limits).duration
        simulator.AdvanceTo(out + 0.8 * DWELL)
        at_goal = measured(simulator, station)
        simulator.AdvanceTo(out + DWELL + back + 0.8 * DWELL)
        at_home = measured(simulator, station)
    finally:
        close_hardware_drivers(station)
    assert np.abs(at_goal - goal).max() < 0.02, at_goal - goal
    assert np.abs(at_home - home).max() < 0.02, at_home - home


def test_impedance_hold_under_an_applied_torque_offset(standin):
    """A constant 3 Nm on joint 1 deflects the held arm by tau / K = 3 / 300 rad, as the stiffness says."""
    held = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
    offset = np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    source = ConstantValueSource(AbstractValue.Make(ImpedanceSetpoint.hold(held)))
    simulator, station = build(TOLERANT, source, torque_offset=offset)
    try:
        initialize(simulator)
        simulator.AdvanceTo(2.0)
        q = measured(simulator, station)
        tau_external = measured(simulator, station, "panda.torque_external")
    finally:
        close_hardware_drivers(station)
    deflection = q - held
    stiffness = load_scenario(SCENARIOS, "Rehearsal").controller.joint_stiffness[0]
    assert deflection[0] == pytest.approx(3.0 / stiffness, abs=2e-3)
    assert np.abs(deflection[1:]).max() < 2e-3
    assert np.all(np.isfinite(tau_external))
