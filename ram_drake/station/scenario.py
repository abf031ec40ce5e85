"""The scenario: everything a station is built from, as typed dataclasses loaded with pydrake's YAML.

Scenarios load in layers (each overriding the one before):
  1. the dataclass defaults below,
  2. a named scenario in a YAML file (diagrams/default.yaml holds `Default`),
  3. inline overrides, e.g. --scenario-text "{simulation_duration: 0.5}".
Every field is commented with its unit. A model instance named `panda` (the arm) and one named
`hand` (the Franka Hand) are expected in the directives; their drivers are `arm` and `hand` below.
"""

import dataclasses as dc
import math
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.lcm import DrakeLcmParams
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from ram_drake.control.impedance_config import ImpedanceControllerConfig
from ram_drake.geometry import CameraIntrinsics


class ScenarioError(ValueError):
    """A scenario file, name or override is invalid; the message names the file and the field."""


@dc.dataclass
class PandaSimDriver:
    """The simulated Franka Control Interface in torque mode.

    Like the real robot, it adds gravity compensation (from a controller model of the arm carrying
    the hand as a rigid payload) to `panda.torque_commanded`, then saturates at the Panda's tau_max.
    """

    gravity_compensation: bool = True  # add g(q) to the command, as libfranka's torque mode does


@dc.dataclass
class PandaLcmDriver:
    """The real Panda through drake-franka-driver in torque mode, over LCM.

    Commands are lcmt_panda_command stamped with wall-clock microseconds (the driver drops commands
    older than 0.1 s and then holds the arm with gravity compensation and damping); status comes
    as lcmt_panda_status. The robot compensates gravity itself, as the simulated driver mimics.
    A watchdog stops the arm (publishes zero torque: gravity compensation only) and ends the run
    when no new status has arrived for state_timeout; commands that are not finite are never sent.
    """

    lcm_bus: str = "default"  # a bus named in Scenario.lcm_buses, e.g. udpm://239.255.76.67:7667?ttl=0
    command_channel: str = "PANDA_COMMAND"
    status_channel: str = "PANDA_STATUS"
    command_period: float = 0.001  # s between published commands
    state_timeout: float = 0.1  # s: watchdog limit on the newest status's age (wall clock)


@dc.dataclass
class PandaLibfrankaDriver:
    """The real Panda (or FR3) through libfranka (pylibfranka) in torque mode, at 1 kHz.

    A process of its own runs libfranka's 1 kHz torque loop; the diagram exchanges the newest state
    and command with it every exchange_period at wall-clock rate (run the scenario in real time).
    The robot compensates gravity itself. Each command answers a state milliseconds old; the loop
    re-linearises it about the freshest state with loop_stiffness and loop_damping.
    Safety (ram_drake.station.safety): the driver waits first_state_timeout for the first state;
    commands that are not finite are never sent; every command is limited to tau_max and dtau_max;
    the arm brakes and stops when the measured state is older than state_timeout (watchdog) or the
    diagram's newest command older than command_timeout; reflexes are reported with the robot's
    error list; `ram-drake hardware recover` clears them.
    pylibfranka 0.21 speaks robot server protocol 10 (robot system 5.9 or newer, as on an FR3); an
    older Panda speaks an older protocol: drive it through drake-franka-driver (!PandaLcmDriver).
    """

    robot_ip: str = "172.16.0.2"  # the robot's FCI address (Franka's default)
    exchange_period: float = 0.002  # s between exchanges with the diagram: the controller's control_period
    first_state_timeout: float = 5.0  # s to wait for the first measured state
    state_timeout: float = 0.1  # s: watchdog limit on the newest measured state's age
    command_timeout: float = 0.1  # s: the 1 kHz loop brakes when the newest command is older
    brake_damping: list[float] = dc.field(
        default_factory=lambda: [40.0, 40.0, 40.0, 40.0, 10.0, 10.0, 5.0]
    )  # Nm s/rad per joint, the stop command's joint damping
    loop_stiffness: list[float] = dc.field(
        default_factory=lambda: [150.0, 150.0, 150.0, 150.0, 60.0, 40.0, 12.0]
    )  # Nm/rad per joint: the 1 kHz loop re-linearises each command about the freshest state with
    # this joint impedance (commands answer a state milliseconds old); set controller.joint_stiffness
    # to the same (diagrams/hardware_libfranka.yaml does)
    loop_damping: list[float] = dc.field(
        default_factory=lambda: [17.15, 17.15, 17.15, 17.15, 10.84, 8.85, 4.85]
    )  # Nm s/rad per joint, likewise (2 zeta sqrt(loop_stiffness), controller.joint_damping_ratio 0.7)
    collision_torque: list[float] = dc.field(
        default_factory=lambda: [40.0, 40.0, 36.0, 36.0, 32.0, 28.0, 24.0]
    )  # Nm per joint: the robot's collision reflex thresholds (franka_ros's defaults, upper)
    collision_force: list[float] = dc.field(
        default_factory=lambda: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
    )  # N (x, y, z), Nm (rx, ry, rz): Cartesian collision reflex thresholds


@dc.dataclass
class FrankaHandLibfrankaDriver:
    """The Franka Hand through libfranka's gripper interface (pylibfranka.Gripper).

    Opening commands become Gripper.move, closing ones Gripper.grasp with the force limit (an
    object of any width counts); the width is read every update_period.
    """

    robot_ip: str = "172.16.0.2"  # the robot's FCI address
    update_period: float = 0.02  # s between width readings and command checks
    speed: float = 0.1  # m/s, finger opening speed for move and grasp
    first_state_timeout: float = 5.0  # s to wait for the first gripper state
    homing: bool = False  # home the fingers (calibrate the width) when the driver starts
    default_force_limit: float = 20.0  # N, used when nothing else drives hand.force_limit


@dc.dataclass
class HandLcmDriver:
    """A Franka Hand bridge over LCM, speaking the lcmt_schunk_wsg_command / _status messages
    (target opening in mm and force in N; measured opening, speed and force)."""

    lcm_bus: str = "default"
    command_channel: str = "HAND_COMMAND"
    status_channel: str = "HAND_STATUS"
    command_period: float = 0.05  # s between published commands
    default_force_limit: float = 20.0  # N, used when nothing else drives hand.force_limit


@dc.dataclass
class HandSimDriver:
    """The simulated Franka Hand: finger width servo (implicit PD in the plant) with a force limit."""

    default_force_limit: float = 20.0  # N per finger, used when nothing else drives hand.force_limit


# pydrake's YAML reads typing.Union (not X | Y).
ArmDriver = typing.Union[PandaSimDriver, PandaLcmDriver, PandaLibfrankaDriver]  # noqa: UP007
HandDriver = typing.Union[HandSimDriver, HandLcmDriver, FrankaHandLibfrankaDriver]  # noqa: UP007


@dc.dataclass
class JointFriction:
    """Coulomb friction on one object joint (Drake's joints have viscous damping only)."""

    model_instance: str
    joint: str
    friction: float  # N (prismatic) or N m (revolute)


def _default_plant_config() -> MultibodyPlantConfig:
    # REFERENCE.md section 6: SAP with near-rigid threshold 0.1 holds grasps (2-5 ms, with the arm's
    # 0.1 kg m^2 rotor inertia); point contact is the fastest model that passed the drawer, door and mug
    # tests. 5 ms: one plant step per control period; the oracle's memory-split success matched 2.5 ms
    # (58/65 both, with 150 grasp seeds) and episodes ran ~1.2x faster.
    return MultibodyPlantConfig(
        time_step=0.005,
        discrete_contact_approximation="sap",
        sap_near_rigid_threshold=0.1,
        contact_model="point",
    )


def _default_lcm_buses() -> dict[str, DrakeLcmParams]:
    # memq://null is in-process and goes nowhere: no socket unless a scenario asks for one.
    return {"default": DrakeLcmParams(lcm_url="memq://null")}


def _default_visualization() -> VisualizationConfig:
    return VisualizationConfig(publish_contacts=False, enable_meshcat_creation=False)


@dc.dataclass
class Scenario:
    simulation_duration: float = 2.0  # s of simulated time for `ram-drake simulate`
    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(publish_every_time_step=False)
    )
    plant_config: MultibodyPlantConfig = dc.field(default_factory=_default_plant_config)
    directives: list[ModelDirective] = dc.field(default_factory=list)
    # Drivers: simulated (drive the plant's "panda" and "hand" instances) or real (LCM); the station's
    # ports are the same either way. In YAML: `arm: !PandaLcmDriver {lcm_bus: robot}`.
    arm: ArmDriver = dc.field(default_factory=PandaSimDriver)
    hand: HandDriver = dc.field(default_factory=HandSimDriver)
    controller: ImpedanceControllerConfig = dc.field(default_factory=ImpedanceControllerConfig)
    cameras: dict[str, CameraConfig] = dc.field(default_factory=dict)  # rendered on demand only
    joint_frictions: list[JointFriction] = dc.field(default_factory=list)  # on object joints
    lcm_buses: dict[str, DrakeLcmParams] = dc.field(default_factory=_default_lcm_buses)
    visualization: VisualizationConfig = dc.field(default_factory=_default_visualization)


DEFAULT_SCENARIO_NAME = "Default"


def load_scenario(
    filename: str | Path | None = None,
    scenario_name: str | None = None,
    scenario_text: str = "{}",
) -> Scenario:
    """Load a scenario in layers: defaults <- filename[scenario_name] <- scenario_text."""
    scenario = Scenario()
    duration_from = "the default scenario"  # the last layer that set simulation_duration
    if filename is not None:
        filename = Path(filename)
        if filename.is_dir():
            files = ", ".join(sorted(path.name for path in filename.glob("*.yaml"))) or "none"
            raise ScenarioError(f"scenario file {filename} is a directory: name a YAML file in it ({files})")
        if not filename.is_file():
            raise ScenarioError(f"scenario file {filename} does not exist")
        name = scenario_name or DEFAULT_SCENARIO_NAME
        with open(filename) as f:
            root = _compose(f, str(filename))
        if not isinstance(root, yaml.MappingNode) or name not in {k.value for k, _ in root.value}:
            names = [k.value for k, _ in root.value] if isinstance(root, yaml.MappingNode) else []
            raise ScenarioError(f"{filename}: no scenario named {name!r}; the file defines {names}")
        node = next(v for k, v in root.value if k.value == name)
        scenario = _load_layer(scenario, node, f"{filename} [{name}]")
        duration_from = f"{filename} [{name}]" if _sets(node, "simulation_duration") else duration_from
    overrides = _compose(scenario_text or "{}", "--scenario-text")
    if overrides is not None:
        scenario = _load_layer(scenario, overrides, "--scenario-text")
        duration_from = "--scenario-text" if _sets(overrides, "simulation_duration") else duration_from
    duration = scenario.simulation_duration
    if not (math.isfinite(duration) and duration > 0):
        raise ScenarioError(
            f"{duration_from}: simulation_duration must be a positive number of seconds, got {duration}"
        )
    return scenario


def _sets(node: yaml.Node, key: str) -> bool:
    """Whether a YAML mapping node has `key`."""
    return isinstance(node, yaml.MappingNode) and any(k.value == key for k, _ in node.value)


def _compose(stream: typing.TextIO | str, where: str) -> yaml.Node | None:
    """The YAML node tree of `stream`; a syntax error is a ScenarioError naming `where` and the line."""
    try:
        return yaml.compose(stream)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = "" if mark is None else f" line {mark.line + 1}, column {mark.column + 1}:"
        problem = getattr(error, "problem", None) or str(error)
        raise ScenarioError(f"{where}:{line} not valid YAML ({problem})") from None


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write the effective scenario (yaml_dump_typed) beside a run's outputs."""
    Path(path).write_text(yaml_dump_typed(scenario, child_name=DEFAULT_SCENARIO_NAME))


def _load_layer(defaults: Scenario, node: yaml.Node, where: str) -> Scenario:
    try:
        return yaml_load_typed(schema=Scenario, data=yaml.serialize(node), defaults=defaults)
    except (RuntimeError, ValueError, TypeError, AssertionError) as error:
        field, message = _locate_error(Scenario, node, ())
        detail = f"field {'.'.join(field)!r}: {message}" if field else str(error)
        raise ScenarioError(f"{where}: {detail}") from None


def _field_types(schema: type) -> dict[str, typing.Any]:
    if dc.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {f.name: hints[f.name] for f in dc.fields(schema)}
    fields = getattr(schema, "__fields__", None)  # pydrake's bound config structs
    return {f.name: f.type for f in fields} if fields else {}


def _locate_error(schema: type, node: yaml.Node, path: tuple[str, ...]) -> tuple[tuple[str, ...], str]:
    """Find the innermost field of `node` that fails to load as `schema`: (path, message)."""
    types = _field_types(schema)
    if not isinstance(node, yaml.MappingNode) or not types:
        return (), ""
    for key, value in node.value:
        if key.value not in types:
            return path + (key.value,), f"unknown field; {schema.__name__} has {sorted(types)}"
        single = yaml.MappingNode(tag="tag:yaml.org,2002:map", value=[(key, value)])
        try:
            yaml_load_typed(schema=schema, data=yaml.serialize(single))
        except (RuntimeError, ValueError, TypeError, AssertionError) as error:
            field_type = types[key.value]
            if typing.get_origin(field_type) is dict and isinstance(value, yaml.MappingNode):
                # A mapping of named configs (cameras, lcm_buses): descend into the entry that fails.
                item_type = typing.get_args(field_type)[1]
                for item_key, item_value in value.value:
                    inner_path, inner_message = _locate_error(item_type, item_value, ())
                    if inner_path:
                        return path + (key.value, item_key.value) + inner_path, inner_message
            inner_path, inner_message = _locate_error(_concrete(field_type, value), value, ())
            return path + (key.value,) + inner_path, inner_message or str(error)
    return (), ""


def _concrete(field_type: typing.Any, node: yaml.Node) -> typing.Any:
    """The schema a YAML node is loaded as: Union members are picked by the node's !Tag."""
    if typing.get_origin(field_type) is typing.Union:
        for option in typing.get_args(field_type):
            if node.tag == f"!{getattr(option, '__name__', '')}":
                return option
        return typing.get_args(field_type)[0]
    return field_type


def camera_intrinsics(config: CameraConfig) -> CameraIntrinsics:
    """The pinhole intrinsics a camera config describes (pixels, (u, v) = (right, down))."""
    cx, cy = config.principal_point()
    return CameraIntrinsics(config.width, config.height, config.focal_x(), config.focal_y(), cx, cy)


def camera_pose_in_world(config: CameraConfig) -> np.ndarray:
    """X_WC (4x4) of the camera's color sensor, from the scenario alone (not from the simulator).

    Only world-fixed cameras have a pose known from the scenario; a camera mounted on a moving body
    needs the robot's measured state and is rejected here.
    """
    base = config.X_PB.base_frame
    if base not in (None, "", "world"):
        raise ScenarioError(
            f"camera {config.name!r} is mounted on {base!r}; only world-fixed cameras have a "
            "scenario-defined X_WC"
        )
    X_PB = config.X_PB.GetDeterministicValue()
    X_BC = config.X_BC.GetDeterministicValue()
    X_BD = config.X_BD.GetDeterministicValue()
    if not RigidTransform(X_BC).IsNearlyEqualTo(RigidTransform(X_BD), 1e-9):
        # Depth is back-projected with the colour camera's pose and intrinsics throughout.
        raise ScenarioError(
            f"camera {config.name!r}: X_BD differs from X_BC; ram_drake needs depth registered to colour"
        )
    return (RigidTransform(X_PB) @ RigidTransform(X_BC)).GetAsMatrix4()
