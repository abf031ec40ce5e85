"""Run a scenario's station in simulation and write what a user wants to see of it."""

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ram_drake import panda
from ram_drake.station.scenario import Scenario, save_scenario
from ram_drake.station.station import MakeStation


@dataclass(frozen=True)
class StationRunResult:
    """What simulate_station measured (to_dict: its JSON form, result.json)."""

    duration_s: float  # simulated
    wall_s: float
    q_final: list[float]  # rad
    hand_width_m: float
    tcp_drift_m: float  # how far the TCP moved while holding its pose
    outputs: dict[str, str]  # files written: name -> path

    @property
    def realtime_factor(self) -> float | None:
        return self.duration_s / self.wall_s if self.wall_s > 0 else None

    def to_dict(self) -> dict:
        return {**asdict(self), "realtime_factor": self.realtime_factor}


def simulate_station(
    scenario: Scenario,
    out_dir: str | Path,
    duration: float | None = None,
    record_meshcat: bool = True,
) -> StationRunResult:
    """Simulate the station holding its initial pose (zero torque command on top of the driver's
    gravity compensation, hand open) and write result.json, scenario.yaml, a camera snapshot per
    camera and, with record_meshcat, a self-contained Meshcat recording (recording.html).

    Returns the result (its to_dict() also written to out_dir/result.json).
    """
    duration = scenario.simulation_duration if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"the simulated duration must be a positive number of seconds, got {duration}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat(MeshcatParams(host="localhost")) if record_meshcat else None

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario, meshcat=meshcat))
    sources = {
        "panda.torque_commanded": np.zeros(panda.NUM_JOINTS),
        "hand.position_commanded": [panda.HAND_OPENING_MAX],
        "hand.force_limit": [scenario.hand.default_force_limit],
    }
    for port, value in sources.items():
        source = builder.AddNamedSystem(f"{port}.source", ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.GetInputPort(port))
    diagram = builder.Build()

    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    station_context = station.GetMyContextFromRoot(context)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    tcp = plant.GetFrameByName("panda_tcp")
    p_WTcp_start = tcp.CalcPoseInWorld(plant_context).translation()

    if meshcat is not None:
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start

    outputs = {"result": str(out_dir / "result.json"), "scenario": str(out_dir / "scenario.yaml")}
    save_scenario(scenario, outputs["scenario"])
    for name in scenario.cameras:
        outputs[f"{name} image"] = str(_save_rgb(station, station_context, name, out_dir))
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        outputs["meshcat recording"] = str(out_dir / "recording.html")
        Path(outputs["meshcat recording"]).write_text(meshcat.StaticHtml())

    p_WTcp_end = tcp.CalcPoseInWorld(plant_context).translation()
    result = StationRunResult(
        duration_s=context.get_time(),
        wall_s=wall,
        q_final=station.GetOutputPort("panda.position_measured").Eval(station_context).tolist(),
        hand_width_m=float(station.GetOutputPort("hand.state_measured").Eval(station_context)[0]),
        tcp_drift_m=float(np.linalg.norm(p_WTcp_end - p_WTcp_start)),
        outputs=outputs,
    )
    Path(outputs["result"]).write_text(json.dumps(result.to_dict(), indent=2))
    return result


def _save_rgb(station, station_context, camera: str, out_dir: Path) -> Path:
    from PIL import Image

    rgba = station.GetOutputPort(f"{camera}.rgb_image").Eval(station_context).data
    path = out_dir / f"{camera}.png"
    Image.fromarray(np.asarray(rgba)[:, :, :3]).save(path)
    return path
