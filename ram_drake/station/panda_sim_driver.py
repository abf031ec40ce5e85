"""The simulated Franka Control Interface in torque mode, and the arm's controller model."""

from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, Gain, Saturation, SharedPointerSystem

from ram_drake import panda
from ram_drake.station.models import make_parser
from ram_drake.station.scenario import PandaSimDriver

ARM_URL = "package://ram_drake_models/panda/panda_arm.sdf"
HAND_PAYLOAD_URL = "package://ram_drake_models/panda/panda_hand_payload.sdf"


def make_arm_controller_plant(
    X_WB: RigidTransform, X_7H: RigidTransform, rotor_inertia: bool = True
) -> MultibodyPlant:
    """The arm carrying the hand as one rigid payload: the model a controller (or the FCI) uses.

    X_WB: pose of panda_link0 in the world; X_7H: pose of panda_hand in panda_link7 (the flange weld).
    Its seven positions and velocities are the arm's joints, in order. rotor_inertia=False drops the
    SDF's reflected rotor inertia (models/panda/generate_panda.py's ROTOR_INERTIA per joint): that is a
    simulation aid steadying the light wrist at 5 ms steps, not part of the real arm's rigid-body
    dynamics, and a controller model of the real arm that carries it over-estimates the TCP's
    apparent inertia (and so over-damps the Cartesian impedance).
    """
    plant = MultibodyPlant(time_step=0.0)
    parser = make_parser(plant)
    (arm,) = parser.AddModels(url=ARM_URL)
    (hand,) = parser.AddModels(url=HAND_PAYLOAD_URL)
    if not rotor_inertia:
        for index in plant.GetJointActuatorIndices():  # (the per-instance query needs a finalized plant)
            actuator = plant.get_mutable_joint_actuator(index)
            if actuator.model_instance() == arm:
                actuator.set_default_rotor_inertia(0.0)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", arm), X_WB)
    plant.WeldFrames(plant.GetFrameByName("panda_link7", arm), plant.GetFrameByName("panda_hand", hand), X_7H)
    plant.Finalize()
    return plant


def make_panda_sim_driver(config: PandaSimDriver, controller_plant: MultibodyPlant) -> Diagram:
    """Diagram with inputs `torque_commanded` (7, Nm) and `state` (14: q, v), outputs `actuation`.

    actuation = clip(torque_commanded + g(q), -tau_max, tau_max), the command the real Panda's joint
    controllers apply in torque mode (libfranka compensates gravity itself).
    """
    builder = DiagramBuilder()
    # The diagram keeps the controller model alive (InverseDynamics only keeps a pointer to it) without
    # making it a subsystem: as one, its 14 continuous states would be integrated by the simulator.
    builder.AddNamedSystem("controller_plant", SharedPointerSystem(controller_plant))
    gravity = builder.AddNamedSystem(
        "gravity_compensation",
        InverseDynamics(controller_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation),
    )
    gravity_gain = builder.AddNamedSystem(
        "gravity_gain", Gain(1.0 if config.gravity_compensation else 0.0, panda.NUM_JOINTS)
    )
    adder = builder.AddNamedSystem("add_gravity", Adder(2, panda.NUM_JOINTS))
    saturation = builder.AddNamedSystem("saturation", Saturation(-panda.TAU_MAX, panda.TAU_MAX))
    builder.Connect(gravity.get_output_port(), gravity_gain.get_input_port())
    builder.Connect(gravity_gain.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), saturation.get_input_port())
    builder.ExportInput(adder.get_input_port(0), "torque_commanded")
    builder.ExportInput(gravity.get_input_port_estimated_state(), "state")
    builder.ExportOutput(saturation.get_output_port(), "actuation")
    diagram = builder.Build()
    diagram.set_name("panda_sim_driver")
    return diagram
