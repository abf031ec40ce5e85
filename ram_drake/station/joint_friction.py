"""Coulomb friction on object joints, which Drake's joints lack (they carry viscous damping only).

    add_joint_friction(builder, plant, scenario.joint_frictions)   # done by MakeStation

applies tau_i = -f_i tanh(v_i / v_s) on each listed joint through the plant's applied generalized
force input: a regularised Coulomb law, nearly f_i once the joint moves faster than v_s. The
smooth law keeps a discrete simulation stable; a joint at rest under a load below f_i creeps at a
fraction of v_s instead of sticking exactly.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem

from ram_drake.station.scenario import JointFriction

STICTION_SPEED = 0.01  # m/s or rad/s: v_s, where the friction reaches tanh(1) = 76% of f


class JointCoulombFriction(LeafSystem):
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
        self._nq, self._nv = plant.num_positions(), plant.num_velocities()
        self._indices, self._forces = [], []
        for instance_name, joint_name, force in frictions:
            joint = plant.GetJointByName(joint_name, plant.GetModelInstanceByName(instance_name))
            if joint.num_velocities() != 1:
                raise ValueError(
                    f"joint {instance_name}::{joint_name} has {joint.num_velocities()} DoF; "
                    "friction applies to one-DoF joints"
                )
            if force < 0:
                raise ValueError(f"friction of {instance_name}::{joint_name} must be >= 0, got {force}")
            self._indices.append(joint.velocity_start())
            self._forces.append(force)
        self._speed = stiction_speed
        self._state = self.DeclareVectorInputPort("state", self._nq + self._nv)
        self.DeclareVectorOutputPort("generalized_force", self._nv, self.CalcGeneralizedForce)

    def CalcGeneralizedForce(self, context: Context, output: BasicVector) -> None:
        v = self._state.Eval(context)[self._nq :]
        tau = np.zeros(self._nv)
        tau[self._indices] = -np.asarray(self._forces) * np.tanh(v[self._indices] / self._speed)
        output.SetFromVector(tau)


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
