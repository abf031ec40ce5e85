"""Step and disturbance responses of the impedance controller on the simulated Panda (for tuning).

    response = simulate_response(scenario, ImpedanceSetpoint(...), duration=2.0)
    response.overshoot(start, goal), response.settling_time(start, goal)

Used by notebooks/impedance_tuning.ipynb and the controller tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, VectorLogSink

from ram_drake import panda
from ram_drake.control.ik import tcp_pose
from ram_drake.control.impedance_config import ImpedanceControllerConfig
from ram_drake.messages import ImpedanceSetpoint
from ram_drake.station.scenario import Scenario
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.controller import ImpedanceController


@dataclass(frozen=True)
class Response:
    """Logged at the control period: times (N,), joint states q, dq (7, N), TCP positions (N, 3) in W,
    commanded torques (7, N)."""

    times: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    p_WG: np.ndarray
    torque: np.ndarray

    def progress(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Fraction (N,) of the way from start to goal, measured along the step (TCP positions)."""
        step = np.asarray(goal, float) - np.asarray(start, float)
        return (self.p_WG - start) @ step / (step @ step)

    def overshoot(self, start: np.ndarray, goal: np.ndarray) -> float:
        """How far past the goal the response went, as a fraction of the step (0 = none)."""
        return max(0.0, float(self.progress(start, goal).max()) - 1.0)

    def settling_time(self, start: np.ndarray, goal: np.ndarray, band: float = 0.05) -> float:
        """First time (s) after which the response stays within band (fraction) of the goal."""
        outside = np.flatnonzero(np.abs(self.progress(start, goal) - 1.0) > band)
        if len(outside) == 0:
            return 0.0
        if outside[-1] == len(self.times) - 1:
            return float("inf")
        return float(self.times[outside[-1] + 1])

    def max_torque_rate(self) -> float:
        """Largest |dtau/dt| (Nm/s) over the run."""
        return float((np.abs(np.diff(self.torque, axis=1)) / np.diff(self.times)).max())


def simulate_response(
    scenario: Scenario,
    setpoint: ImpedanceSetpoint | None,
    duration: float,
    config: ImpedanceControllerConfig | None = None,
    initial_velocity: np.ndarray | None = None,
    controller_plant: MultibodyPlant | None = None,
) -> Response:
    """Run the station under the impedance controller tracking a constant setpoint from Q_HOME.

    initial_velocity (7, rad/s) starts the arm moving: an impulsive disturbance.
    """
    controller_plant = controller_plant or MakeArmControllerPlant(scenario)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    controller = builder.AddNamedSystem(
        "controller", ImpedanceController(controller_plant, config or scenario.controller)
    )
    if setpoint is not None:
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(setpoint)))
        builder.Connect(source.get_output_port(), controller.GetInputPort("setpoint"))
    builder.Connect(
        station.GetOutputPort("panda.state_estimated"), controller.GetInputPort("panda.state_estimated")
    )
    builder.Connect(
        controller.GetOutputPort("panda.torque_commanded"), station.GetInputPort("panda.torque_commanded")
    )
    for port, value in (("hand.position_commanded", [panda.HAND_OPENING_MAX]), ("hand.force_limit", [20.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.GetInputPort(port))
    period = controller.config.control_period
    state_log = builder.AddSystem(VectorLogSink(2 * panda.NUM_JOINTS, publish_period=period))
    torque_log = builder.AddSystem(VectorLogSink(panda.NUM_JOINTS, publish_period=period))
    builder.Connect(station.GetOutputPort("panda.state_estimated"), state_log.get_input_port())
    builder.Connect(controller.GetOutputPort("panda.torque_commanded"), torque_log.get_input_port())
    diagram = builder.Build()

    simulator = Simulator(diagram)
    if initial_velocity is not None:
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        plant.SetVelocities(plant_context, plant.GetModelInstanceByName("panda"), initial_velocity)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    states, torques = state_log.FindLog(context), torque_log.FindLog(context)
    q = states.data()[: panda.NUM_JOINTS]
    p_WG = np.array([tcp_pose(controller_plant, qk)[:3, 3] for qk in q.T])
    return Response(states.sample_times(), q, states.data()[panda.NUM_JOINTS :], p_WG, torques.data())
