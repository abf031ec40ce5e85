"""One manipulation episode as a diagram: station, affordance source, grasp planner, sequencer, controller.

    affordance source (oracle or RAM perception) -> GraspPlannerSystem -> Sequencer -> ImpedanceController
                                                                              |-> hand commands
    station (sim or hardware) <- torques / hand commands; -> measured state, camera images

The affordance source is any system with an `affordance` output (a WorldAffordance); RAM's own
perception system and the simulation-only oracle both qualify.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus, OutputPort
from pydrake.systems.primitives import VectorLogSink

from ram_drake import panda
from ram_drake.control.grasp_planner import GraspPlannerConfig
from ram_drake.control.sequencing import SequencerConfig
from ram_drake.station.scenario import Scenario, camera_intrinsics, camera_pose_in_world
from ram_drake.station.station import MakeArmControllerPlant, MakeStation
from ram_drake.systems.affordance_visualizer import AffordanceVisualizer
from ram_drake.systems.controller import ImpedanceController
from ram_drake.systems.grasp_planner import GraspPlannerSystem
from ram_drake.systems.sequencer import Sequencer

# (builder, station) -> the output port carrying the episode's WorldAffordance.
AffordanceSource = Callable[[DiagramBuilder, Diagram], OutputPort]


@dataclass
class EpisodeConfig:
    camera: str = "camera0"  # the camera the grasp planner (and perception) look through
    random_seed: int = 0
    sequencer: SequencerConfig = field(default_factory=SequencerConfig)
    grasp_planner: GraspPlannerConfig = field(default_factory=GraspPlannerConfig)


def build_episode_diagram(
    scenario: Scenario,
    affordance_source: AffordanceSource,
    config: EpisodeConfig | None = None,
    meshcat: Meshcat | None = None,
) -> Diagram:
    """The whole episode diagram; subsystems are named station, controller, sequencer, grasp_planner
    (and, with meshcat, affordance_visualizer: the affordance and the grasp drawn in the scene)."""
    config = config or EpisodeConfig()
    if config.camera not in scenario.cameras:
        raise ValueError(f"the episode looks through camera {config.camera!r}, which the scenario lacks")
    camera = scenario.cameras[config.camera]
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario, meshcat=meshcat))
    controller_plant = MakeArmControllerPlant(scenario)
    controller = builder.AddNamedSystem(
        "controller", ImpedanceController(controller_plant, scenario.controller)
    )
    sequencer = builder.AddNamedSystem("sequencer", Sequencer(controller_plant, config.sequencer))
    planner = builder.AddNamedSystem(
        "grasp_planner",
        GraspPlannerSystem(
            controller_plant,
            camera_intrinsics(camera),
            camera_pose_in_world(camera),
            config.grasp_planner,
            random_seed=config.random_seed,
        ),
    )
    affordance = affordance_source(builder, station)

    builder.Connect(
        station.GetOutputPort("panda.state_estimated"), controller.GetInputPort("panda.state_estimated")
    )
    builder.Connect(
        controller.GetOutputPort("panda.torque_commanded"), station.GetInputPort("panda.torque_commanded")
    )
    builder.Connect(sequencer.GetOutputPort("setpoint"), controller.GetInputPort("setpoint"))
    builder.Connect(
        station.GetOutputPort("panda.state_estimated"), sequencer.GetInputPort("panda.state_estimated")
    )
    for port in ("hand.state_measured", "hand.grasp_state", "panda.torque_external"):
        builder.Connect(station.GetOutputPort(port), sequencer.GetInputPort(port))
    for port in ("hand.position_commanded", "hand.force_limit"):
        builder.Connect(sequencer.GetOutputPort(port), station.GetInputPort(port))
    builder.Connect(affordance, sequencer.GetInputPort("affordance"))
    builder.Connect(affordance, planner.GetInputPort("affordance"))
    builder.Connect(
        station.GetOutputPort(f"{config.camera}.depth_image"), planner.GetInputPort("depth_image")
    )
    builder.Connect(
        station.GetOutputPort("panda.position_measured"), planner.GetInputPort("panda.position_measured")
    )
    builder.Connect(planner.GetOutputPort("grasp_plan"), sequencer.GetInputPort("grasp_plan"))

    if meshcat is not None:  # the affordance and the chosen grasp, drawn beside the robot
        visualizer = builder.AddNamedSystem("affordance_visualizer", AffordanceVisualizer(meshcat))
        builder.Connect(sequencer.GetOutputPort("status"), visualizer.GetInputPort("status"))

    torque_log = builder.AddNamedSystem(
        "torque_log", VectorLogSink(panda.NUM_JOINTS, publish_period=scenario.controller.control_period)
    )
    builder.Connect(controller.GetOutputPort("panda.torque_commanded"), torque_log.get_input_port())
    diagram = builder.Build()
    diagram.set_name("episode")
    return diagram


@dataclass
class EpisodeResult:
    finished: bool  # the sequencer reached DONE or FAILED before the time limit
    phase: str
    reason: str
    sim_time: float  # s
    wall_time: float  # s
    phases: list[tuple[float, str]]
    max_abs_torque: list[float]  # Nm per joint, over the whole episode
    max_torque_rate: list[float]  # Nm/s per joint

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the simulation loop (grasp planning included)."""
        return self.sim_time / self.wall_time


def make_simulator(diagram: Diagram, scenario: Scenario) -> Simulator:
    """A Simulator for an episode diagram, configured by the scenario (not yet initialised)."""
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    return simulator


def run_episode(
    simulator: Simulator,
    time_limit: float,
    done: Callable[[float], bool],
    period: float = 0.1,
) -> EpisodeResult:
    """Simulate an episode diagram until time_limit, or until done(t) (called every `period` s of
    simulated time, from a Simulator monitor) returns True."""
    diagram = simulator.get_system()
    context = simulator.get_mutable_context()
    sequencer = diagram.GetSubsystemByName("sequencer")
    sequencer_context = sequencer.GetMyContextFromRoot(context)
    simulator.Initialize()
    next_sample = context.get_time() + period

    def monitor(root_context: Context) -> EventStatus:
        # A sample at the end of the first step on or after each multiple of `period` (on it: every
        # step ends on the 5 ms grid of the plant and the controller).
        nonlocal next_sample
        t = root_context.get_time()
        if t < next_sample - 1e-9:
            return EventStatus.DidNothing()
        while next_sample <= t + 1e-9:
            next_sample += period
        if done(t):
            return EventStatus.ReachedTermination(diagram, "the episode ended")
        return EventStatus.Succeeded()

    start = time.perf_counter()
    simulator.set_monitor(monitor)
    try:
        simulator.AdvanceTo(time_limit)
    finally:
        simulator.clear_monitor()
    wall = time.perf_counter() - start
    status = sequencer.GetOutputPort("status").Eval(sequencer_context)
    log = diagram.GetSubsystemByName("torque_log").FindLog(context)
    torques, times = log.data(), log.sample_times()
    if torques.shape[1] > 1:
        rates = np.abs(np.diff(torques, axis=1)) / np.maximum(np.diff(times), 1e-12)
        max_rate = rates.max(axis=1).tolist()
    else:
        max_rate = [0.0] * panda.NUM_JOINTS
    return EpisodeResult(
        finished=status.finished,
        phase=status.phase.value,
        reason=status.reason,
        sim_time=context.get_time(),
        wall_time=wall,
        phases=list(status.history),
        max_abs_torque=np.abs(torques).max(axis=1).tolist() if torques.size else [0.0] * panda.NUM_JOINTS,
        max_torque_rate=max_rate,
    )
