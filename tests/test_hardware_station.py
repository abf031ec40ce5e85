"""The hardware station: the same ports as the simulated one, and real LCM traffic on an in-process bus."""

import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status, lcmt_schunk_wsg_command, lcmt_schunk_wsg_status
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from ram_drake.station.hand_lcm_driver import make_hand_lcm_driver
from ram_drake.station.hardware import pace_in_real_time
from ram_drake.station.panda_lcm_driver import make_panda_lcm_driver
from ram_drake.station.safety import InvalidCommandError, StaleStateError
from ram_drake.station.scenario import HandLcmDriver, PandaLcmDriver, ScenarioError, load_scenario
from ram_drake.station.station import MakeStation
from tests.doubles.systems import Stall

SCENARIOS = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
HARDWARE = "{arm: !PandaLcmDriver {}, hand: !HandLcmDriver {}, lcm_buses: {default: {lcm_url: 'memq://'}}}"


def port_names(system):
    inputs = {system.get_input_port(i).get_name() for i in range(system.num_input_ports())}
    outputs = {system.get_output_port(i).get_name() for i in range(system.num_output_ports())}
    return inputs, outputs


@pytest.fixture(scope="module")
def hardware():
    return MakeStation(load_scenario(SCENARIOS, "Smoke", HARDWARE))


def test_hardware_station_has_the_sim_station_ports(hardware):
    sim_inputs, sim_outputs = port_names(MakeStation(load_scenario(SCENARIOS, "Smoke")))
    inputs, outputs = port_names(hardware)
    assert inputs == sim_inputs
    assert outputs == sim_outputs - {"plant.body_poses"}  # ground truth exists only in simulation


def panda_status(q: np.ndarray) -> lcmt_panda_status:
    status = lcmt_panda_status()
    status.num_joints = 7
    status.joint_position = q.tolist()
    status.joint_position_desired = q.tolist()
    status.joint_velocity = [0.01] * 7
    status.joint_velocity_desired = [0.0] * 7
    status.joint_acceleration_desired = [0.0] * 7
    status.joint_torque = [2.0] * 7
    status.joint_torque_desired = [0.0] * 7
    status.joint_torque_external = [0.5, 0, 0, 0, 0, 0, -0.25]
    return status


def run_with_bus(driver, lcm, inputs: dict, duration: float = 0.06):
    """Simulate a driver diagram while pumping the in-process LCM bus every step."""
    context = driver.CreateDefaultContext()
    for name, value in inputs.items():
        driver.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(driver, context)
    t = 0.0
    while t < duration:
        lcm.HandleSubscriptions(0)
        t += 0.002
        simulator.AdvanceTo(t)
    lcm.HandleSubscriptions(0)
    return context


def test_arm_driver_status_in_torque_commands_out():
    lcm = DrakeLcm("memq://")
    commands = []
    lcm.Subscribe("PANDA_COMMAND", lambda data: commands.append(lcmt_panda_command.decode(data)))
    driver = make_panda_lcm_driver(PandaLcmDriver(), lcm)
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.6, 0.7])
    lcm.Publish("PANDA_STATUS", panda_status(q).encode())
    before = time.time()
    torque = np.arange(1.0, 8.0)
    context = run_with_bus(driver, lcm, {"torque_commanded": torque})
    assert driver.GetOutputPort("position_measured").Eval(context) == pytest.approx(q)
    assert driver.GetOutputPort("state_estimated").Eval(context)[7:] == pytest.approx([0.01] * 7)
    # The Panda's external torque sign is flipped to Drake's convention.
    assert driver.GetOutputPort("torque_external").Eval(context)[[0, 6]] == pytest.approx([-0.5, 0.25])
    assert commands, "no lcmt_panda_command was published"
    command = commands[-1]
    assert list(command.joint_torque) == pytest.approx(torque) and command.control_mode_expected == 4
    assert abs(command.utime / 1e6 - before) < 5.0  # wall-clock stamp, as drake-franka-driver expects
    # Commands beyond tau_max are clipped before they leave.
    context = run_with_bus(driver, lcm, {"torque_commanded": np.full(7, 500.0)}, duration=0.004)
    assert max(commands[-1].joint_torque) == pytest.approx(87.0)


def test_hand_driver_commands_and_grasp_state():
    lcm = DrakeLcm("memq://")
    commands = []
    lcm.Subscribe("HAND_COMMAND", lambda data: commands.append(lcmt_schunk_wsg_command.decode(data)))
    driver = make_hand_lcm_driver(HandLcmDriver(), lcm)
    status = lcmt_schunk_wsg_status()
    status.actual_position_mm, status.actual_speed_mm_per_s, status.actual_force = 31.0, 0.0, 12.0
    lcm.Publish("HAND_STATUS", status.encode())
    context = run_with_bus(driver, lcm, {"position_commanded": [0.0], "force_limit": [15.0]}, duration=0.1)
    width, rate = driver.GetOutputPort("state_measured").Eval(context)
    assert width == pytest.approx(0.031) and rate == pytest.approx(0.0)
    assert driver.GetOutputPort("grasp_state").Eval(context)[0] == 1.0  # stopped 31 mm short of closed
    assert commands and commands[-1].target_position_mm == pytest.approx(0.0)
    assert commands[-1].force == pytest.approx(15.0)


def test_mixed_drivers_are_rejected():
    with pytest.raises(ScenarioError, match="both be simulated or both be real"):
        MakeStation(load_scenario(SCENARIOS, "Smoke", "{arm: !PandaLcmDriver {}}"))


def test_the_hardware_scenario_builds_with_the_same_ports():
    path = SCENARIOS.with_name("hardware.yaml")
    # The file talks UDP multicast to the robot; the test keeps it in-process.
    scenario = load_scenario(path, "Hardware", "{lcm_buses: {robot: {lcm_url: 'memq://'}}}")
    inputs, outputs = port_names(MakeStation(scenario))
    assert "panda.torque_commanded" in inputs and "camera0.depth_image" in outputs
    assert scenario.simulator_config.target_realtime_rate == 1.0


def test_arm_driver_watchdog_stops_the_arm_when_the_status_goes_stale():
    """Statuses every 2 ms, then none: within state_timeout the driver publishes a zero-torque command
    (gravity compensation only) and ends the run with StaleStateError."""
    lcm = DrakeLcm("memq://")
    commands = []
    lcm.Subscribe("PANDA_COMMAND", lambda data: commands.append(lcmt_panda_command.decode(data)))
    limit = 0.05
    driver = make_panda_lcm_driver(PandaLcmDriver(state_timeout=limit), lcm)
    context = driver.CreateDefaultContext()
    driver.GetInputPort("torque_commanded").FixValue(context, np.full(7, 3.0))
    simulator = Simulator(driver, context)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.6, 0.7])
    t = 0.0
    for i in range(50):  # a live robot: a fresh status every step (its sensors never repeat)
        lcm.Publish("PANDA_STATUS", panda_status(q + 1e-5 * i).encode())
        lcm.HandleSubscriptions(0)
        t += 0.002
        simulator.AdvanceTo(t)
    assert commands[-1].joint_torque == pytest.approx([3.0] * 7)
    stale_since = time.time()
    with pytest.raises(StaleStateError) as raised:
        while t < 2.0:  # the robot went silent
            lcm.HandleSubscriptions(0)
            t += 0.002
            simulator.AdvanceTo(t)
    lcm.HandleSubscriptions(0)
    assert raised.value.age < limit + 0.02 and time.time() - stale_since < limit + 0.05
    assert list(commands[-1].joint_torque) == [0.0] * 7  # the stop command went out last


def test_arm_driver_never_publishes_a_nan_command():
    lcm = DrakeLcm("memq://")
    commands = []
    lcm.Subscribe("PANDA_COMMAND", lambda data: commands.append(lcmt_panda_command.decode(data)))
    driver = make_panda_lcm_driver(PandaLcmDriver(), lcm)
    lcm.Publish("PANDA_STATUS", panda_status(np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.6, 0.7])).encode())
    torque = np.ones(7)
    torque[3] = np.nan
    with pytest.raises(InvalidCommandError):
        run_with_bus(driver, lcm, {"torque_commanded": torque}, duration=0.01)
    lcm.HandleSubscriptions(0)
    assert all(np.all(np.isfinite(c.joint_torque)) for c in commands)


def wall_time_after_a_stall(paced: bool) -> tuple[float, list[float]]:
    """Wall time (s) the 0.4 s of simulated time after a 0.3 s stall took, and the prior monitor's calls."""
    builder = DiagramBuilder()
    builder.AddSystem(Stall(at=0.1, seconds=0.3))
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    calls = []

    def monitor(context):
        calls.append(context.get_time())
        return EventStatus.DidNothing()

    simulator.set_monitor(monitor)
    if paced:
        pace_in_real_time(simulator)
    simulator.Initialize()
    simulator.AdvanceTo(0.2)  # through the stall
    start = time.monotonic()
    simulator.AdvanceTo(0.6)
    return time.monotonic() - start, calls


def test_real_time_pacing_delays_what_follows_a_stall_instead_of_bursting():
    wall, calls = wall_time_after_a_stall(paced=True)
    assert 0.37 < wall < 1.5  # 0.4 s of simulated time take 0.4 s (more on a busy machine)
    assert calls and calls[-1] == pytest.approx(0.6)  # the monitor set before still runs
    bursting, _ = wall_time_after_a_stall(paced=False)
    assert bursting < 0.25  # Drake's own pacing makes the stall up in a burst (measured 0.1 s)
