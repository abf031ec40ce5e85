"""The simulated Franka Hand: a width servo with a grip-force limit, like the real gripper's grasp.

The finger joints carry implicit PD actuators (models/panda/panda_hand.sdf, drake:controller_gains),
stable at any time step for 15 g fingers. This driver chooses their targets: each finger heads for
half the commanded width, but never further than force_limit / kp beyond where it is, so the force
a finger presses with stays within the limit, as in the real hand's force-controlled grasp.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ram_drake import panda

FINGER_KP = 2000.0  # N/m, must match drake:controller_gains in models/panda/panda_hand.sdf


class HandSimDriverSystem(LeafSystem):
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
    the command by more than 2 mm, width above 2 mm), else 0: the Franka Hand's `is_grasped`.
    """

    def __init__(self):
        super().__init__()
        self._position = self.DeclareVectorInputPort("position_commanded", 1)
        self._force_limit = self.DeclareVectorInputPort("force_limit", 1)
        self._state = self.DeclareVectorInputPort("state", 4)
        self.DeclareVectorOutputPort("desired_state", 4, self.CalcDesiredState)
        self.DeclareVectorOutputPort("state_measured", 2, self.CalcStateMeasured)
        self.DeclareVectorOutputPort("grasp_state", 1, self.CalcGraspState)

    def CalcDesiredState(self, context, output: BasicVector) -> None:
        q = self._state.Eval(context)[:2]
        width_desired = np.clip(self._position.Eval(context)[0], 0.0, panda.HAND_OPENING_MAX)
        force_limit = np.clip(self._force_limit.Eval(context)[0], 0.0, panda.GRASP_FORCE_MAX)
        reach = force_limit / FINGER_KP
        q_desired = q + np.clip(0.5 * width_desired - q, -reach, reach)
        output.SetFromVector(np.concatenate([q_desired, np.zeros(2)]))

    def CalcStateMeasured(self, context, output: BasicVector) -> None:
        q1, q2, v1, v2 = self._state.Eval(context)
        output.SetFromVector([q1 + q2, v1 + v2])

    def CalcGraspState(self, context, output: BasicVector) -> None:
        q1, q2, v1, v2 = self._state.Eval(context)
        width_commanded = self._position.Eval(context)[0]
        output.SetFromVector([float(is_holding(q1 + q2, v1 + v2, width_commanded))])


MIN_OBJECT_WIDTH = 0.002  # m: closed narrower than this, the fingers hold nothing
STALL_GAP = 0.002  # m: fingers this far short of their command are blocked by an object
STOPPED_RATE = 0.01  # m/s


def is_holding(width: float, width_rate: float, width_commanded: float) -> bool:
    """Whether a closing hand has stopped on an object (rather than on itself or in free motion)."""
    return bool(
        width > MIN_OBJECT_WIDTH and width - width_commanded > STALL_GAP and abs(width_rate) < STOPPED_RATE
    )
