"""MakeStation: the simulated Panda station, built from a Scenario, with <instance>.<signal> ports.

Ports (the hardware station will offer the same ones):

- inputs: panda.torque_commanded (7, Nm, gravity is compensated by the driver as on the real
  robot), hand.position_commanded (1, m finger opening), hand.force_limit (1, N per finger).
- outputs: panda.position_measured (7, rad), panda.velocity_estimated (7, rad/s),
  panda.state_estimated (14: q, v), panda.torque_measured (7, Nm: the joint torques applied,
  gravity compensation included), panda.torque_external (7, Nm: joint torques caused by contact,
  in Drake's sign convention), hand.state_measured (2: width m, width rate m/s), hand.grasp_state
  (1: 1 while holding an object, else 0), and for every
  camera NAME in the scenario: NAME.rgb_image, NAME.depth_image (32F, metres), NAME.label_image.
Simulation only: plant.body_poses (ground truth, for success checks and the oracle affordance; the
hardware station has no such port and perception never reads it).
Camera intrinsics and X_WC come from the scenario (ram_drake.station.scenario.camera_intrinsics,
camera_pose_in_world), never from the simulator.

The cameras look at a SceneGraph of their own, posed from the plant's state only when an image is
evaluated: a render engine in the plant's SceneGraph would have every geometry's pose updated at
every physics step (for contact), which costs more than the physics step itself.
"""

from pydrake.geometry import Meshcat, SceneGraph
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.primitives import Demultiplexer
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.visualization import ApplyVisualizationConfig

from ram_drake import panda
from ram_drake.station.cameras import add_camera
from ram_drake.station.hand_sim_driver import HandSimDriverSystem
from ram_drake.station.joint_friction import add_joint_friction
from ram_drake.station.models import make_parser
from ram_drake.station.panda_sim_driver import make_arm_controller_plant, make_panda_sim_driver
from ram_drake.station.scenario import HandSimDriver, PandaSimDriver, Scenario, ScenarioError

ARM_INSTANCE = "panda"
HAND_INSTANCE = "hand"


def MakeStation(scenario: Scenario, meshcat: Meshcat | None = None) -> Diagram:
    """Build the station the scenario describes: simulated, or the real robot when its drivers are real
    ones, LCM or libfranka (ram_drake.station.hardware). With meshcat=None nothing is visualised (no
    sockets)."""
    simulated = (isinstance(scenario.arm, PandaSimDriver), isinstance(scenario.hand, HandSimDriver))
    if not all(simulated):
        if any(simulated):
            raise ScenarioError(
                "arm and hand drivers must both be simulated or both be real (LCM or libfranka)"
            )
        if meshcat is not None:
            raise ScenarioError("Meshcat visualisation is not available for the hardware station yet")
        from ram_drake.station.hardware import MakeHardwareStation

        return MakeHardwareStation(scenario)
    return _make_sim_station(scenario, meshcat)


def _make_sim_station(scenario: Scenario, meshcat: Meshcat | None) -> Diagram:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    _add_models(plant, scenario)
    arm = plant.GetModelInstanceByName(ARM_INSTANCE)
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)

    _add_arm(builder, plant, arm, scenario)
    _add_hand(builder, plant, hand)
    _add_cameras(builder, plant, scenario)

    if scenario.joint_frictions:
        add_joint_friction(builder, plant, scenario.joint_frictions)
    # Ground truth for evaluation and the simulation-only oracle; never wired to perception.
    builder.ExportOutput(plant.get_body_poses_output_port(), "plant.body_poses")
    lcm_buses = ApplyLcmBusConfig(scenario.lcm_buses, builder)
    if meshcat is not None:
        ApplyVisualizationConfig(
            scenario.visualization,
            builder,
            lcm_buses=lcm_buses,
            plant=plant,
            scene_graph=scene_graph,
            meshcat=meshcat,
        )
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram


def _add_cameras(builder: DiagramBuilder, plant: MultibodyPlant, scenario: Scenario) -> None:
    """The scenario's cameras, rendering a copy of the plant's models posed at the plant's state.

    The copy is never simulated (MultibodyPositionToGeometryPose only reads its kinematics, and keeps
    it alive); models load in the same order, so its bodies, and the label image's body-index labels,
    are the plant's.
    """
    for name, config in scenario.cameras.items():
        if config.name != name:
            raise ScenarioError(f"cameras.{name}: name is {config.name!r}; it must equal the key {name!r}")
    if not scenario.cameras:
        return
    camera_plant = MultibodyPlant(time_step=0.0)
    camera_scene_graph = builder.AddNamedSystem("camera_scene_graph", SceneGraph())
    camera_plant.RegisterAsSourceForSceneGraph(camera_scene_graph)
    _add_models(camera_plant, scenario)
    poses = builder.AddNamedSystem(
        "camera_poses", MultibodyPositionToGeometryPose(camera_plant, input_multibody_state=True)
    )
    builder.Connect(plant.get_state_output_port(), poses.get_input_port())
    builder.Connect(
        poses.get_output_port(), camera_scene_graph.get_source_pose_port(camera_plant.get_source_id())
    )
    for name, config in scenario.cameras.items():
        sensor = add_camera(builder, config, camera_plant, camera_scene_graph)
        builder.ExportOutput(sensor.color_image_output_port(), f"{name}.rgb_image")
        builder.ExportOutput(sensor.depth_image_32F_output_port(), f"{name}.depth_image")
        builder.ExportOutput(sensor.label_image_output_port(), f"{name}.label_image")


def MakeArmControllerPlant(scenario: Scenario) -> MultibodyPlant:
    """The arm carrying the hand as a payload, mounted where the scenario's directives put it.

    The model controllers and planners use (7 positions). In simulation it is the one inside the
    driver, the simulated arm's own dynamics; for the real robot (arm: !PandaLcmDriver or
    !PandaLibfrankaDriver) it has no rotor inertia, which only the simulated arm carries
    (make_arm_controller_plant).
    """
    plant = MultibodyPlant(time_step=0.0)
    _add_models(plant, scenario)
    return _controller_plant_for(plant, rotor_inertia=isinstance(scenario.arm, PandaSimDriver))


def _add_models(plant: MultibodyPlant, scenario: Scenario) -> None:
    try:
        ProcessModelDirectives(ModelDirectives(directives=scenario.directives), plant, make_parser(plant))
    except RuntimeError as error:
        raise ScenarioError(f"directives: {error}") from None
    for name in (ARM_INSTANCE, HAND_INSTANCE):
        if not plant.HasModelInstanceNamed(name):
            raise ScenarioError(
                f"directives: no model instance named {name!r} (the arm must be 'panda', the hand 'hand')"
            )
    plant.Finalize()


def _controller_plant_for(plant: MultibodyPlant, rotor_inertia: bool = True) -> MultibodyPlant:
    context = plant.CreateDefaultContext()
    arm = plant.GetModelInstanceByName(ARM_INSTANCE)
    X_WB = plant.GetFrameByName("panda_link0", arm).CalcPoseInWorld(context)
    X_7H = plant.CalcRelativeTransform(
        context, plant.GetFrameByName("panda_link7", arm), plant.GetFrameByName("panda_hand")
    )
    return make_arm_controller_plant(X_WB, X_7H, rotor_inertia)


def _add_arm(builder: DiagramBuilder, plant: MultibodyPlant, arm, scenario: Scenario) -> None:
    controller_plant = _controller_plant_for(plant)
    driver = builder.AddNamedSystem(
        f"{ARM_INSTANCE}.driver", make_panda_sim_driver(scenario.arm, controller_plant)
    )
    state = plant.get_state_output_port(arm)
    builder.Connect(state, driver.GetInputPort("state"))
    builder.Connect(driver.GetOutputPort("actuation"), plant.get_actuation_input_port(arm))
    demux = builder.AddNamedSystem(
        f"{ARM_INSTANCE}.state_demux", Demultiplexer([panda.NUM_JOINTS, panda.NUM_JOINTS])
    )
    builder.Connect(state, demux.get_input_port())
    builder.ExportInput(driver.GetInputPort("torque_commanded"), f"{ARM_INSTANCE}.torque_commanded")
    builder.ExportOutput(demux.get_output_port(0), f"{ARM_INSTANCE}.position_measured")
    builder.ExportOutput(demux.get_output_port(1), f"{ARM_INSTANCE}.velocity_estimated")
    builder.ExportOutput(state, f"{ARM_INSTANCE}.state_estimated")
    builder.ExportOutput(driver.GetOutputPort("actuation"), f"{ARM_INSTANCE}.torque_measured")
    builder.ExportOutput(
        plant.get_generalized_contact_forces_output_port(arm), f"{ARM_INSTANCE}.torque_external"
    )


def _add_hand(builder: DiagramBuilder, plant: MultibodyPlant, hand) -> None:
    driver = builder.AddNamedSystem(f"{HAND_INSTANCE}.driver", HandSimDriverSystem())
    builder.Connect(plant.get_state_output_port(hand), driver.GetInputPort("state"))
    builder.Connect(driver.GetOutputPort("desired_state"), plant.get_desired_state_input_port(hand))
    builder.ExportInput(driver.GetInputPort("position_commanded"), f"{HAND_INSTANCE}.position_commanded")
    builder.ExportInput(driver.GetInputPort("force_limit"), f"{HAND_INSTANCE}.force_limit")
    builder.ExportOutput(driver.GetOutputPort("state_measured"), f"{HAND_INSTANCE}.state_measured")
    builder.ExportOutput(driver.GetOutputPort("grasp_state"), f"{HAND_INSTANCE}.grasp_state")
