"""Scenario cameras as Drake RgbdSensors that render only when an output is evaluated."""

from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from ram_drake.station.scenario import ScenarioError


def add_camera(
    builder: DiagramBuilder, config: CameraConfig, plant: MultibodyPlant, scene_graph: SceneGraph
) -> RgbdSensor:
    """Add an RgbdSensor for `config`, posed by config.X_PB on its base frame (default: world).

    No publisher is attached: images are rendered only when a downstream system (perception, on
    demand) evaluates the sensor's output ports, never on a timer.
    """
    if config.renderer_class not in ("", "RenderEngineVtk"):
        raise ScenarioError(
            f"camera {config.name!r}: renderer_class {config.renderer_class!r} is not available "
            "headless here; use RenderEngineVtk"
        )
    if not scene_graph.HasRenderer(config.renderer_name):
        scene_graph.AddRenderer(config.renderer_name, MakeRenderEngineVtk(RenderEngineVtkParams()))
    color_camera, depth_camera = config.MakeCameras()
    base = config.X_PB.base_frame or "world"
    try:
        parent = plant.GetFrameByName(base) if base != "world" else plant.world_frame()
    except RuntimeError as error:
        raise ScenarioError(f"camera {config.name!r}: X_PB.base_frame {base!r}: {error}") from None
    X_PB = RigidTransform(config.X_PB.GetDeterministicValue())
    sensor = RgbdSensor(
        parent_id=plant.GetBodyFrameIdOrThrow(parent.body().index()),
        X_PB=parent.GetFixedPoseInBodyFrame() @ X_PB,
        color_camera=color_camera,
        depth_camera=depth_camera,
    )
    sensor.set_name(f"rgbd_sensor_{config.name}")
    builder.AddSystem(sensor)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor
