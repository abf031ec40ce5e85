"""The simulated Franka Hand: a width servo with a grip-force limit, like the real gripper's grasp.

The finger joints carry implicit PD actuators (models/panda/panda_hand.sdf, drake:controller_gains),
stable at any time step for 15 g fingers. This driver chooses their targets: each finger heads for
half the commanded width, but never further than force_limit / kp beyond where it is, so the force
a finger presses with stays within the limit, as in the real hand's force-controlled grasp.

The driver runs at every plant step, so its law is a symbolic expression evaluated in C++ (a
SymbolicVectorSystem), not Python: `hand_driver_outputs` writes it once, over floats or symbols.
"""

from __future__ import annotations

import numpy as np
from pydrake import symbolic
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from ram_drake import panda

FINGER_KP = 2000.0  # N/m, must match drake:controller_gains in models/panda/panda_hand.sdf
MIN_OBJECT_WIDTH = 0.002  # m: closed narrower than this, the fingers hold nothing
STALL_GAP = 0.002  # m: fingers this far short of their command are blocked by an object
STOPPED_RATE = 0.01  # m/s


def is_holding(width: float, width_rate: float, width_commanded: float) -> bool:
    """Whether a closing hand has stopped on an object (rather than on itself or in free motion)."""
    return bool(
        width > MIN_OBJECT_WIDTH and width - width_commanded > STALL_GAP and abs(width_rate) < STOPPED_RATE
    )


def _clamp(value, low, high):
    return symbolic.min(symbolic.max(value, low), high)


def hand_driver_outputs(width_commanded, force_limit, q1, q2, v1, v2) -> list:
    """The driver's law as symbolic expressions of its inputs (symbolic.Variable or Expression):
    [q1_d, q2_d, 0, 0] for the finger actuators, [width, width rate], and grasp_state (1 or 0)."""
    width_desired = _clamp(width_commanded, 0.0, panda.HAND_OPENING_MAX)
    reach = _clamp(force_limit, 0.0, panda.GRASP_FORCE_MAX) / FINGER_KP
    width, rate = q1 + q2, v1 + v2
    holding = symbolic.logical_and(
        width > MIN_OBJECT_WIDTH,
        width - width_commanded > STALL_GAP,
        symbolic.abs(rate) < STOPPED_RATE,
    )
    return [
        q1 + _clamp(0.5 * width_desired - q1, -reach, reach),
        q2 + _clamp(0.5 * width_desired - q2, -reach, reach),
        symbolic.Expression(0.0),
        symbolic.Expression(0.0),
        width,
        rate,
        symbolic.if_then_else(holding, 1.0, 0.0),
    ]


class HandSimDriverSystem(Diagram):
    """Finger-width command and force limit -> the finger actuators' desired state.

    .. pydrake_system::

        name: HandSimDriverSystem
        input_ports:
        - position_commanded
        - force_limit
        - state
        output_ports:
        - desired_state
        - state_measured
        - grasp_state

    position_commanded: desired opening (m, 0 .. 0.08), the distance between the finger pads.
    force_limit: the most each finger may press with (N, clipped to the hand's 70 N).
    state: the hand instance's [q1, q2, v1, v2] (each finger's travel along its own axis, m).
    desired_state: [q1_d, q2_d, 0, 0] for the plant's PD actuators. state_measured: [width (m),
    width rate (m/s)]. grasp_state: 1 while holding something (closing, fingers stopped short of
    the command by more than 2 mm, width above 2 mm), else 0: the Franka Hand's `is_grasped`
    (`is_holding`).
    """

    def __init__(self):
        super().__init__()
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([1, 1, 4]))
        u = np.array([symbolic.Variable(name) for name in ("w_cmd", "f_max", "q1", "q2", "v1", "v2")])
        law = builder.AddNamedSystem(
            "law", SymbolicVectorSystem(input=u, output=np.array(hand_driver_outputs(*u)))
        )
        outputs = builder.AddNamedSystem("outputs", Demultiplexer([4, 2, 1]))
        builder.Connect(inputs.get_output_port(), law.get_input_port())
        builder.Connect(law.get_output_port(), outputs.get_input_port())
        for index, name in enumerate(("position_commanded", "force_limit", "state")):
            builder.ExportInput(inputs.get_input_port(index), name)
        for index, name in enumerate(("desired_state", "state_measured", "grasp_state")):
            builder.ExportOutput(outputs.get_output_port(index), name)
        builder.BuildInto(self)
