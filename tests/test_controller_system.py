"""The impedance controller LeafSystem on the simulated Panda: step responses and torque limits."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, VectorLogSink

from ram_drake import panda
from ram_drake.control.ik import tcp_pose
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.controller import ControllerConfig, ImpedanceController, ImpedanceSetpoint

SCENARIO = load_scenario(
    Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default", "{cameras: {}}"
)


@pytest.fixture(scope="module")
def controller_plant():
    return MakeArmControllerPlant(SCENARIO)


def simulate(controller_plant, setpoint: ImpedanceSetpoint | None, duration: float, config=None):
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(SCENARIO))
    controller = builder.AddNamedSystem("controller", ImpedanceController(controller_plant, config))
    if setpoint is not None:
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(setpoint)))
        builder.Connect(source.get_output_port(), controller.GetInputPort("setpoint"))
    builder.Connect(station.GetOutputPort("panda.state_estimated"), controller.GetInputPort("panda.state_estimated"))
    builder.Connect(controller.GetOutputPort("panda.torque_commanded"), station.GetInputPort("panda.torque_commanded"))
    for port, value in (("hand.position_commanded", [0.08]), ("hand.force_limit", [20.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.GetInputPort(port))
    period = controller.config.control_period
    state_log = builder.AddSystem(VectorLogSink(14, publish_period=period))
    torque_log = builder.AddSystem(VectorLogSink(7, publish_period=period))
    builder.Connect(station.GetOutputPort("panda.state_estimated"), state_log.get_input_port())
    builder.Connect(controller.GetOutputPort("panda.torque_commanded"), torque_log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    return state_log.FindLog(context), torque_log.FindLog(context)


def assert_within_torque_limits(torque_log, period):
    tau = torque_log.data()
    assert np.all(np.abs(tau) <= panda.TAU_MAX[:, None] + 1e-9)
    rates = np.abs(np.diff(tau, axis=1)) / period
    assert rates.max() <= panda.DTAU_MAX * (1 + 1e-9)


def test_joint_step_settles_without_overshoot(controller_plant):
    step = np.array([0.2, 0.15, -0.1, 0.15, 0.2, -0.15, 0.3])
    q_goal = panda.Q_HOME + step
    states, torques = simulate(controller_plant, ImpedanceSetpoint("joint", q_goal), 2.5)
    q = states.data()[:7]
    progress = (q - panda.Q_HOME[:, None]) / step[:, None]
    assert progress.max() <= 1.05
    assert np.abs(q[:, -1] - q_goal).max() < 0.01
    assert_within_torque_limits(torques, ControllerConfig().control_period)


@pytest.mark.parametrize("axis", [0, 2])
def test_cartesian_step_settles_without_overshoot(controller_plant, axis):
    X_goal = tcp_pose(controller_plant, panda.Q_HOME)
    X_goal[axis, 3] += 0.05
    setpoint = ImpedanceSetpoint("cartesian", panda.Q_HOME, X_WG_desired=X_goal)
    states, torques = simulate(controller_plant, setpoint, 2.5)
    positions = np.array([tcp_pose(controller_plant, q)[:3, 3] for q in states.data()[:7].T[::5]])
    progress = (positions[:, axis] - positions[0, axis]) / 0.05
    assert progress.max() <= 1.05
    assert np.linalg.norm(positions[-1] - X_goal[:3, 3]) < 0.005
    assert_within_torque_limits(torques, ControllerConfig().control_period)


def test_far_setpoint_saturates_at_tau_max_and_the_rate_limit(controller_plant):
    q_goal = panda.Q_HOME.copy()
    q_goal[0] += 1.5  # 600 Nm/rad x 1.5 rad: far beyond joint 1's 87 Nm
    states, torques = simulate(controller_plant, ImpedanceSetpoint("joint", q_goal), 0.3)
    tau = torques.data()
    assert tau[0].max() == pytest.approx(panda.TAU_MAX[0])
    assert_within_torque_limits(torques, ControllerConfig().control_period)
    # Reaching 87 Nm from 0 at 1000 Nm/s takes at least 87 ms.
    first = torques.sample_times()[np.argmax(tau[0] >= panda.TAU_MAX[0] - 1e-9)]
    assert first >= 0.087 - 1e-9


def test_without_a_setpoint_it_only_damps(controller_plant):
    # An unconnected setpoint means "stay where you are": no pull anywhere, damping only.
    states, torques = simulate(controller_plant, None, 1.0)
    assert np.abs(torques.data()).max() < 0.5
    assert np.abs(states.data()[:7, -1] - panda.Q_HOME).max() < 1e-3
