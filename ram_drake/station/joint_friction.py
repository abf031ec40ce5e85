"""Coulomb friction on object joints, which Drake's joints lack (they carry viscous damping only).

    add_joint_friction(builder, plant, scenario.joint_frictions)   # done by MakeStation

applies tau_i = -f_i tanh(v_i / v_s) on each listed joint through the plant's applied generalized
force input: a regularised Coulomb law, nearly f_i once the joint moves faster than v_s. The
smooth law keeps a discrete simulation stable; a joint at rest under a load below f_i creeps at a
fraction of v_s instead of sticking exactly. The law runs at every plant step, so it is a symbolic
expression evaluated in C++ (a SymbolicVectorSystem), not Python.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from pydrake import symbolic
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import SymbolicVectorSystem

from ram_drake.station.scenario import JointFriction

STICTION_SPEED = 0.01  # m/s or rad/s: v_s, where the friction reaches tanh(1) = 76% of f


class JointCoulombFriction(Diagram):
    """Plant state -> generalized friction forces on the listed joints.

    .. pydrake_system::

        name: JointCoulombFriction
        input_ports:
        - state
        output_ports:
        - generalized_force

    state: the plant's full state [q; v]. generalized_force: num_velocities() values (N or N m),
    zero except on the listed joints.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        frictions: Iterable[tuple[str, str, float]],
        stiction_speed: float = STICTION_SPEED,
    ):
        super().__init__()
        if stiction_speed <= 0:
            raise ValueError(f"stiction_speed must be positive (m/s or rad/s), got {stiction_speed}")
        nq, nv = plant.num_positions(), plant.num_velocities()
        x = np.array([symbolic.Variable(f"x{i}") for i in range(nq + nv)])
        tau = [symbolic.Expression(0.0)] * nv
        for instance_name, joint_name, force in frictions:
            joint = plant.GetJointByName(joint_name, plant.GetModelInstanceByName(instance_name))
            if joint.num_velocities() != 1:
                raise ValueError(
                    f"joint {instance_name}::{joint_name} has {joint.num_velocities()} DoF; "
                    "friction applies to one-DoF joints"
                )
            if force < 0:
                raise ValueError(f"friction of {instance_name}::{joint_name} must be >= 0, got {force}")
            index = joint.velocity_start()
            tau[index] = -force * symbolic.tanh(x[nq + index] / stiction_speed)
        builder = DiagramBuilder()
        law = builder.AddNamedSystem("law", SymbolicVectorSystem(input=x, output=np.array(tau)))
        builder.ExportInput(law.get_input_port(), "state")
        builder.ExportOutput(law.get_output_port(), "generalized_force")
        builder.BuildInto(self)


def add_joint_friction(
    builder: DiagramBuilder, plant: MultibodyPlant, frictions: Iterable[JointFriction]
) -> JointCoulombFriction:
    """Add a JointCoulombFriction for the scenario's joint frictions and wire it to the plant's state
    output and applied generalized force input (which it then owns)."""
    triples = [(f.model_instance, f.joint, f.friction) for f in frictions]
    system = builder.AddNamedSystem("object_joint_friction", JointCoulombFriction(plant, triples))
    builder.Connect(plant.get_state_output_port(), system.GetInputPort("state"))
    builder.Connect(
        system.GetOutputPort("generalized_force"), plant.get_applied_generalized_force_input_port()
    )
    return system
