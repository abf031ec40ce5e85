"""The episode's affordance and chosen grasp drawn in Meshcat, so a recording shows what RAM decided.

Under Meshcat path `prefix` (default "affordance", i.e. /drake/affordance in the viewer's tree):
- `contact`: a sphere at the contact point p_WC;
- `direction`: an arrow (`direction/shaft`, `direction/head`) from p_WC along direction_W;
- `grasp`: the planned grasp pose X_WG (the TCP frame of the Panda hand: z_G the approach, y_G the
  closing axis), a triad (`grasp/x`, `grasp/y`, `grasp/z`: red, green, blue) and a sketch of the
  open hand (`grasp/fingers/left`, `grasp/fingers/right`, `grasp/palm`).
Each group is hidden until the sequencer's status carries its value, and is shown (and placed) from
then on; with Meshcat recording, the changes are keyed at the simulated time, so the recording's
animation shows them appear when the sequencer perceived and planned.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from ram_drake.messages import Phase, SequencerStatus
from ram_drake.panda import HAND_OPENING_MAX

CONTACT_RADIUS = 0.012  # m
ARROW_LENGTH = 0.15  # m, shaft and head together
ARROW_RADIUS = 0.006  # m, the shaft's
HEAD_LENGTH = 0.035  # m
TRIAD_LENGTH = 0.08  # m
TRIAD_RADIUS = 0.003  # m
FINGER_SIZE = (0.012, 0.012, 0.045)  # m, x y z of a finger's box (z along the approach)
CONTACT_RGBA = Rgba(1.0, 0.0, 1.0, 1.0)  # magenta
DIRECTION_RGBA = Rgba(1.0, 0.6, 0.0, 1.0)  # orange
HAND_RGBA = Rgba(0.2, 0.8, 0.3, 0.6)  # translucent green
GROUPS = ("contact", "direction", "grasp")


class AffordanceVisualizer(LeafSystem):
    """Draws the sequencer's affordance (contact, direction) and grasp plan in Meshcat.

    .. pydrake_system::

        name: AffordanceVisualizer
        input_ports:
        - status

    status: the Sequencer's SequencerStatus. Every publish_period (s) the drawing is made to match it:
    a pure function of the status, so the system keeps no state.
    """

    def __init__(self, meshcat: Meshcat, prefix: str = "affordance", publish_period: float = 0.05):
        super().__init__()
        self._meshcat = meshcat
        self._prefix = prefix.rstrip("/")
        empty = SequencerStatus(Phase.PLAN, "", None, None, ())
        self._status = self.DeclareAbstractInputPort("status", AbstractValue.Make(empty))
        self.DeclareInitializationPublishEvent(self._Initialize)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._Publish)

    def path(self, group: str) -> str:
        """The Meshcat path of one of GROUPS ("contact", "direction", "grasp")."""
        return f"{self._prefix}/{group}"

    def _Initialize(self, context: Context) -> EventStatus:
        meshcat = self._meshcat
        meshcat.SetObject(self.path("contact"), Sphere(CONTACT_RADIUS), CONTACT_RGBA)
        shaft = ARROW_LENGTH - HEAD_LENGTH
        meshcat.SetObject(f"{self.path('direction')}/shaft", Cylinder(ARROW_RADIUS, shaft), DIRECTION_RGBA)
        meshcat.SetTransform(f"{self.path('direction')}/shaft", RigidTransform([0.0, 0.0, 0.5 * shaft]))
        head = MeshcatCone(HEAD_LENGTH, 2.5 * ARROW_RADIUS, 2.5 * ARROW_RADIUS)
        meshcat.SetObject(f"{self.path('direction')}/head", head, DIRECTION_RGBA)
        # The cone's point is at its origin, its base at +z: turned over, the point at the arrow's end.
        meshcat.SetTransform(
            f"{self.path('direction')}/head",
            RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, ARROW_LENGTH]),
        )
        grasp = self.path("grasp")
        for axis, rgba in enumerate((Rgba(1, 0, 0, 1), Rgba(0, 1, 0, 1), Rgba(0, 0, 1, 1))):
            name = f"{grasp}/{'xyz'[axis]}"
            meshcat.SetObject(name, Cylinder(TRIAD_RADIUS, TRIAD_LENGTH), rgba)
            meshcat.SetTransform(name, _along_axis(axis, 0.5 * TRIAD_LENGTH))
        half_opening = 0.5 * HAND_OPENING_MAX + 0.5 * FINGER_SIZE[1]
        for side, sign in (("left", 1.0), ("right", -1.0)):
            name = f"{grasp}/fingers/{side}"
            meshcat.SetObject(name, Box(*FINGER_SIZE), HAND_RGBA)
            meshcat.SetTransform(name, RigidTransform([0.0, sign * half_opening, -0.5 * FINGER_SIZE[2]]))
        palm = Box(FINGER_SIZE[0], 2 * half_opening + FINGER_SIZE[1], FINGER_SIZE[0])
        meshcat.SetObject(f"{grasp}/palm", palm, HAND_RGBA)
        meshcat.SetTransform(f"{grasp}/palm", RigidTransform([0.0, 0.0, -FINGER_SIZE[2]]))
        self._Publish(context)
        return EventStatus.Succeeded()

    def _Publish(self, context: Context) -> EventStatus:
        status = self._status.Eval(context)
        t = context.get_time()
        affordance, plan = status.affordance, status.plan
        poses = {
            "contact": None if affordance is None else RigidTransform(affordance.p_WC),
            "direction": None
            if affordance is None
            else RigidTransform(_z_towards(affordance.direction_W), affordance.p_WC),
            "grasp": None if plan is None else RigidTransform(np.asarray(plan.X_WG_grasp)),
        }
        for group, X_WP in poses.items():
            if X_WP is not None:
                self._meshcat.SetTransform(self.path(group), X_WP, t)
            self._meshcat.SetProperty(self.path(group), "visible", X_WP is not None, t)
        return EventStatus.Succeeded()


def _along_axis(axis: int, offset: float) -> RigidTransform:
    """The pose of a z-aligned cylinder turned onto `axis` (0 x, 1 y, 2 z), centred offset along it."""
    rotation = (RotationMatrix.MakeYRotation(np.pi / 2), RotationMatrix.MakeXRotation(-np.pi / 2))
    position = np.zeros(3)
    position[axis] = offset
    return RigidTransform(rotation[axis] if axis < 2 else RotationMatrix(), position)


def _z_towards(direction: np.ndarray) -> RotationMatrix:
    """A rotation whose z axis is the unit vector `direction`."""
    return RotationMatrix.MakeFromOneVector(np.asarray(direction, dtype=float), 2)
