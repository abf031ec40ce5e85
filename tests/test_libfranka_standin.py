"""The libfranka drivers against the stand-in robot (franka-sim over the real protocol on 127.0.0.1).

Each test starts its own stand-in (port 1337: tests run one after another) and tears it down,
closing every libfranka client first (an open Robot blocks the next connection). The diagrams run
in real time, through the station's ports and the project's impedance controller.
"""

from __future__ import annotations

import faulthandler
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantValueSource, ConstantVectorSource

from ram_drake import panda
from ram_drake.control.ik import solve_tcp_ik, tcp_pose
from ram_drake.control.sequencing import Phase, SequencerConfig
from ram_drake.control.trajectory import JointLimits, JointState, plan_joint_motion
from ram_drake.messages import ImpedanceSetpoint, WorldAffordance, empty_grasp_plan
from ram_drake.station.hardware import close_hardware_drivers, pace_in_real_time
from ram_drake.station.libfranka_arm_loop import recover_robot
from ram_drake.station.safety import (
    InvalidCommandError,
    ReflexError,
    RobotConnectionError,
    RobotFault,
    StaleStateError,
)
from ram_drake.station.scenario import load_scenario
from ram_drake.station.standin import StandinRobot
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.controller import ImpedanceController
from ram_drake.systems.rehearsal import DWELL, JointMotionSetpoints
from ram_drake.systems.sequencer import Sequencer
from tests.doubles.systems import VectorAfter

SCENARIOS = Path(__file__).resolve().parents[1] / "diagrams" / "hardware_libfranka.yaml"
# The Rehearsal scenario allows a shared machine's pauses (0.5 s timeouts; a robot computer keeps the
# 0.1 s defaults). The watchdog test sets its own limit.
TOLERANT = "{}"
TEST_TIMEOUT = 150.0  # s: a hung test ends the run with tracebacks instead of hanging CI


@pytest.fixture
def standin(tmp_path):
    faulthandler.dump_traceback_later(TEST_TIMEOUT, exit=True)
    robot = StandinRobot(record_torques=tmp_path / "torques.npy", log_path=tmp_path / "franka-sim.log")
    robot.start()
    yield robot
    robot.stop()
    faulthandler.cancel_dump_traceback_later()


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
    pace_in_real_time(simulator)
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
    # The 1 kHz loop's joint stiffness is a quarter of the simulation's: the light wrist joint 7 has
    # settled to within 0.021 rad 0.8 s into the dwell on a loaded machine, the others within 0.005.
    assert np.abs(at_goal - goal).max() < 0.03, at_goal - goal
    assert np.abs(at_home - home).max() < 0.03, at_home - home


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


HOME = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])  # the stand-in's start


def hold() -> ConstantValueSource:
    return ConstantValueSource(AbstractValue.Make(ImpedanceSetpoint.hold(HOME)))


def advance_until_fault(simulator, until: float) -> tuple[RobotFault | None, float]:
    """AdvanceTo(until); the RobotFault it raised (or None) and the wall time it was raised at."""
    try:
        simulator.AdvanceTo(until)
    except RobotFault as error:
        return error, time.monotonic()
    return None, time.monotonic()


def test_server_killed_mid_motion_is_a_typed_error_within_2_s(standin):
    simulator, station = build(
        TOLERANT, JointMotionSetpoints([np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])])
    )
    try:
        initialize(simulator)
        simulator.AdvanceTo(0.3)  # moving
        standin.kill()
        killed = time.monotonic()
        error, raised = advance_until_fault(simulator, 10.0)
    finally:
        close_hardware_drivers(station)
    assert isinstance(error, RobotFault), error
    assert raised - killed < 2.0


def test_stale_state_stops_the_arm_within_the_watchdog_limit(standin):
    limit = 0.2
    arm = f"robot_ip: 127.0.0.1, state_timeout: {limit}, command_timeout: 1.0"
    scenario = f"{{arm: !PandaLibfrankaDriver {{{arm}}}}}"
    simulator, station = build(scenario, hold())
    try:
        initialize(simulator)
        simulator.AdvanceTo(0.3)
        standin.pause()  # no more states (the robot's controller froze)
        paused = time.monotonic()
        error, raised = advance_until_fault(simulator, 10.0)
        driver = station.GetSubsystemByName("panda.driver")
        stop_requested = driver._loop.block.get("stop_request") != 0
        standin.resume()
    finally:
        close_hardware_drivers(station)
    assert isinstance(error, StaleStateError), error
    assert limit < error.age < limit + 0.15  # caught within one exchange (plus this machine's jitter)
    assert raised - paused < limit + 0.3
    assert stop_requested  # the 1 kHz loop was told to brake and end the motion


def test_limit_violating_and_nan_commands_never_reach_the_wire(standin):
    """A 40 Nm step (joint 1) and 30 Nm on joint 7 (tau_max 12), then NaN: checked where franka-sim
    receives the datagrams."""
    offset = np.array([40.0, 0, 0, 0, 0, 0, 30.0])
    # The offset and NaN come in after the controller, as a faulty controller's output would.
    builder = DiagramBuilder()
    scenario = load_scenario(SCENARIOS, "Rehearsal", TOLERANT)
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    controller = builder.AddNamedSystem(
        "controller", ImpedanceController(MakeArmControllerPlant(scenario), scenario.controller)
    )
    builder.Connect(builder.AddSystem(hold()).get_output_port(), controller.GetInputPort("setpoint"))
    builder.Connect(
        station.GetOutputPort("panda.state_estimated"), controller.GetInputPort("panda.state_estimated")
    )
    adder = builder.AddSystem(Adder(2, panda.NUM_JOINTS))
    builder.Connect(controller.GetOutputPort("panda.torque_commanded"), adder.get_input_port(0))
    builder.Connect(
        builder.AddSystem(VectorAfter(offset, nan_at=0.8)).get_output_port(), adder.get_input_port(1)
    )
    builder.Connect(adder.get_output_port(), station.GetInputPort("panda.torque_commanded"))
    for port, value in (("hand.position_commanded", [0.08]), ("hand.force_limit", [20.0])):
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(value)).get_output_port(), station.GetInputPort(port)
        )
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    try:
        initialize(simulator)
        error, _ = advance_until_fault(simulator, 5.0)
    finally:
        close_hardware_drivers(station)
    standin.stop()
    received = standin.recorded_torques()
    assert isinstance(error, InvalidCommandError), error
    times, tau = received[:, 0], received[:, 1:]
    assert len(tau) > 100 and np.all(np.isfinite(tau))  # the NaN never left
    assert np.all(np.abs(tau) <= panda.TAU_MAX + 1e-9)  # joint 7 held at 12 Nm, not 30
    assert np.abs(tau[:, 6]).max() == pytest.approx(panda.TAU_MAX[6], abs=0.5)
    # The 40 Nm step arrives as a ramp of at most dtau_max (1000 Nm/s), measured over >= 20 ms windows
    # (1 Nm of slack for the receipt times' jitter).
    later = np.searchsorted(times, times + 0.02)
    valid = later < len(times)
    rates = np.abs(tau[later[valid]] - tau[valid]) / (times[later[valid]] - times[valid])[:, None]
    assert rates.max() <= panda.DTAU_MAX + 1.0 / 0.02


OBJECT_WIDTH = 0.03  # m: the stand-in's virtual object between the fingers (it has nothing to grasp)


@pytest.fixture
def standin_with_object(tmp_path):
    faulthandler.dump_traceback_later(TEST_TIMEOUT, exit=True)
    robot = StandinRobot(log_path=tmp_path / "franka-sim.log", gripper_object_width=OBJECT_WIDTH)
    robot.start()
    yield robot
    robot.stop()
    faulthandler.cancel_dump_traceback_later()


def test_a_grasp_less_post_contact_motion_through_the_episode_sequencer(standin_with_object):
    """The episode's Sequencer drives the stand-in through the station's ports and the project's
    controller: pre-grasp (joint motion), approach (Cartesian line), close (on the virtual object),
    the post-contact motion along the affordance (Cartesian impedance, soft across the pull), release
    and retreat. Nothing resists the pull: the hand moves in free space."""
    scenario = load_scenario(SCENARIOS, "Rehearsal", TOLERANT)
    plant = MakeArmControllerPlant(scenario)
    q_grasp = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
    X_WG_grasp = tcp_pose(plant, q_grasp)
    X_WG_pregrasp = X_WG_grasp.copy()
    X_WG_pregrasp[:3, 3] -= 0.08 * X_WG_grasp[:3, 2]  # back along the approach axis
    plan = replace(
        empty_grasp_plan(),
        X_WG_pregrasp=X_WG_pregrasp,
        X_WG_grasp=X_WG_grasp,
        q_pregrasp=solve_tcp_ik(plant, X_WG_pregrasp, q_grasp),
        q_grasp=q_grasp,
        width=OBJECT_WIDTH,
    )
    up = np.array([0.0, 0.0, 1.0])  # the affordance: lift, like a lid
    affordance = WorldAffordance(X_WG_grasp[:3, 3], up)
    config = SequencerConfig(post_contact_distance=0.08, perception_posture=None)  # nothing to perceive

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    controller = builder.AddNamedSystem("controller", ImpedanceController(plant, scenario.controller))
    sequencer = builder.AddNamedSystem("sequencer", Sequencer(plant, config))
    for port, value in (("affordance", affordance), ("grasp_plan", plan)):
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(value)))
        builder.Connect(source.get_output_port(), sequencer.GetInputPort(port))
    state = station.GetOutputPort("panda.state_estimated")
    builder.Connect(state, sequencer.GetInputPort("panda.state_estimated"))
    builder.Connect(state, controller.GetInputPort("panda.state_estimated"))
    for port in ("hand.state_measured", "hand.grasp_state", "panda.torque_external"):
        builder.Connect(station.GetOutputPort(port), sequencer.GetInputPort(port))
    for port in ("hand.position_commanded", "hand.force_limit"):
        builder.Connect(sequencer.GetOutputPort(port), station.GetInputPort(port))
    builder.Connect(sequencer.GetOutputPort("setpoint"), controller.GetInputPort("setpoint"))
    builder.Connect(
        controller.GetOutputPort("panda.torque_commanded"), station.GetInputPort("panda.torque_commanded")
    )
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    pace_in_real_time(simulator)
    sequencer_context = sequencer.GetMyContextFromRoot(simulator.get_context())
    try:
        initialize(simulator)
        widths = []
        while simulator.get_context().get_time() < 15.0:
            simulator.AdvanceTo(simulator.get_context().get_time() + 0.1)
            s = sequencer_context.get_abstract_state(0).get_value().state
            if s.phase == Phase.POST_CONTACT:
                widths.append(measured(simulator, station, "hand.state_measured")[0])
            if s.phase in (Phase.DONE, Phase.FAILED):
                break
        X_WG_end = tcp_pose(plant, measured(simulator, station))
    finally:
        close_hardware_drivers(station)
    assert s.phase == Phase.DONE and not s.reason, (s.phase, s.reason)
    assert [phase for _, phase in s.history] == [
        "plan", "pregrasp", "approach", "close", "post_contact", "release", "retreat", "done"
    ]  # fmt: skip
    # Held the virtual object all along the post-contact motion, then let it go.
    assert widths and np.allclose(widths, OBJECT_WIDTH, atol=0.003)
    assert measured(simulator, station, "hand.state_measured")[0] > 0.07
    # It moved the distance along the affordance, little across it (soft across: 100 N/m; measured
    # 7-11 deg off), and the retreat took the hand back along its approach axis from where the pull
    # ended. (The pull may overshoot the distance: while the diagram stalls, the 1 kHz loop holds the
    # last command, whose lead keeps pulling against the loop's joint stiffness.)
    motion = s.post_contact.p_last - X_WG_grasp[:3, 3]
    assert s.post_contact.travelled >= config.post_contact_distance
    assert motion @ up > config.post_contact_distance - 0.01
    assert np.degrees(np.arccos(motion @ up / np.linalg.norm(motion))) < 20.0
    retreat = (X_WG_end[:3, 3] - s.post_contact.p_last) @ -X_WG_end[:3, 2]
    assert retreat == pytest.approx(config.retreat_distance, abs=0.02)
    assert np.linalg.norm(X_WG_end[:3, 3] - s.X_WG_hold[:3, 3]) < 0.01  # where the retreat's line ends


def test_a_reflex_is_reported_with_the_robots_errors_and_recovery_lets_the_arm_move_again(tmp_path):
    """An 80 Nm push on joint 4 (on top of the controller's hold) swings the arm faster than its
    velocity limits: with limits enforced the stand-in stops it with a reflex, as the robot would."""
    faulthandler.dump_traceback_later(TEST_TIMEOUT, exit=True)
    push = np.array([0.0, 0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    try:
        with StandinRobot(log_path=tmp_path / "franka-sim.log", enforce_motion_limits=True) as standin:
            simulator, station = build(TOLERANT, hold(), torque_offset=push)
            try:
                initialize(simulator)
                error, _ = advance_until_fault(simulator, 5.0)
            finally:
                close_hardware_drivers(station)
            assert isinstance(error, ReflexError), error
            assert error.errors and all("velocity_violation" in name for name in error.errors), error.errors
            # franka-sim ends a reflex with the client's session (a robot keeps it until recovered), so
            # there is nothing left to clear here; recovery still connects, clears and lets go.
            assert recover_robot(standin.host) == []
            goal = HOME + np.array([0.15, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            simulator, station = build(TOLERANT, JointMotionSetpoints([goal]))
            try:
                initialize(simulator)
                start = measured(simulator, station)
                limits = JointLimits.panda(velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.3)
                simulator.AdvanceTo(plan_joint_motion(JointState.at_rest(start), goal, limits).duration + 0.8)
                q = measured(simulator, station)
            finally:
                close_hardware_drivers(station)
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert np.abs(q - goal).max() < 0.02  # after the recovery the drivers move the arm again


def test_recover_robot_without_a_robot_is_a_typed_error():
    with pytest.raises(RobotConnectionError, match="127.0.0.1"):
        recover_robot("127.0.0.1")  # no stand-in is running: connection refused
