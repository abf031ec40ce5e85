"""The oracle affordance (simulation only): contact on the handle, direction from the object's joint.

It reads ground-truth body poses, so it is never part of RAM: it exists to test the control stack and
to give the benchmark an upper bound. Convention: "open" moves the object's joint towards larger
values (drawers slide out, doors swing open), "close" towards smaller ones; "pickup" lifts along +z.

Open and pickup grasp the handle (or graspable part). Close pushes (ram_drake.messages
.CONTACT_FOR_TASK_KIND): a drawer on its front beside the handle (a fingertip slides off a bar or
climbs over it), straight in; a door on its outer face halfway between the hinge and the handle
(pushed near its free edge, a fingertip slides off as the door turns), along the door's arc there.
Push contacts lie at the depth of the handle's centre, a few cm in front of the face: the push
closes the gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint
from pydrake.systems.framework import Context, LeafSystem

from ram_drake.messages import WorldAffordance, contact_for_task_kind


@dataclass(frozen=True)
class OracleTarget:
    """What the oracle needs to know of the task's object (from the task suite's object spec)."""

    model_instance: str  # model instance name in the plant
    handle_body: str  # body carrying the handle (or the graspable part)
    p_BC: np.ndarray  # contact point on the handle, in that body's frame (m)
    kind: str  # "open" | "close" | "pickup"
    joint: str | None = None  # the DoF of interest (None for pickup)
    # A door is pushed at this fraction of the way from its hinge to its handle.
    push_fraction: float = 0.5
    # A drawer is pushed this far (m) beside the end of its handle (the box of handle_size, R_BP):
    # the hand body, 30 mm to either side of the fingers, passes the handle's end with room.
    push_beside_handle: float = 0.07
    handle_size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, the handle's box
    R_BP: np.ndarray = field(default_factory=lambda: np.eye(3))  # the box's axes in the body frame


class OracleAffordanceSystem(LeafSystem):
    """Ground-truth WorldAffordance of the target object.

    .. pydrake_system::

        name: OracleAffordanceSystem
        input_ports:
        - plant.body_poses
        output_ports:
        - affordance
    """

    def __init__(self, plant: MultibodyPlant, target: OracleTarget):
        super().__init__()
        if target.kind not in ("open", "close", "pickup"):
            raise ValueError(f"oracle target kind must be open, close or pickup, got {target.kind!r}")
        instance = plant.GetModelInstanceByName(target.model_instance)
        self._handle_index = plant.GetBodyByName(target.handle_body, instance).index()
        self._p_BC = np.asarray(target.p_BC, dtype=float)
        self._kind = target.kind
        self._push_fraction = target.push_fraction
        self._push_beside = target.push_beside_handle
        self._handle_half_size = 0.5 * np.asarray(target.handle_size, dtype=float)
        self._R_BP = np.asarray(target.R_BP, dtype=float)
        self._joint = None
        if target.kind != "pickup":
            if target.joint is None:
                raise ValueError(f"an {target.kind} target needs its joint")
            joint = plant.GetJointByName(target.joint, instance)
            if not isinstance(joint, PrismaticJoint | RevoluteJoint):
                raise ValueError(
                    f"joint {target.joint!r} is {type(joint).__name__}: need prismatic or revolute"
                )
            self._joint = joint
            self._parent_index = joint.frame_on_parent().body().index()
            self._X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        self._poses = self.DeclareAbstractInputPort(
            "plant.body_poses", AbstractValue.Make([RigidTransform()] * plant.num_bodies())
        )
        self.DeclareAbstractOutputPort(
            "affordance",
            lambda: AbstractValue.Make(WorldAffordance(np.zeros(3), np.array([0.0, 0, 1]))),
            self._CalcAffordance,
        )

    def affordance(self, body_poses: list[RigidTransform]) -> WorldAffordance:
        p_WC = body_poses[int(self._handle_index)] @ self._p_BC
        contact = contact_for_task_kind(self._kind)
        if self._kind == "pickup":
            return WorldAffordance(p_WC, np.array([0.0, 0.0, 1.0]), contact=contact)
        X_WF = body_poses[int(self._parent_index)] @ self._X_PF
        sign = 1.0 if self._kind == "open" else -1.0
        if isinstance(self._joint, PrismaticJoint):
            direction_W = X_WF.rotation() @ self._joint.translation_axis()
            if contact == "push":
                X_WB = body_poses[int(self._handle_index)]
                p_WC = self._beside_handle(p_WC, X_WB.rotation().matrix() @ self._R_BP, direction_W)
        else:
            axis_W = X_WF.rotation() @ self._joint.revolute_axis()
            if contact == "push":
                # From the hinge line (at the handle's height) towards the handle.
                p_WH = X_WF.translation() + ((p_WC - X_WF.translation()) @ axis_W) * axis_W
                p_WC = p_WH + self._push_fraction * (p_WC - p_WH)
            direction_W = np.cross(axis_W, p_WC - X_WF.translation())
        return WorldAffordance(p_WC, sign * direction_W, contact=contact)

    def _beside_handle(self, p_WH: np.ndarray, R_WP: np.ndarray, slide_W: np.ndarray) -> np.ndarray:
        """A point on the front beside the handle centred at p_WH: across the slide, level, on the
        side nearer the robot's base (the world origin), past the handle's box by push_beside."""
        across = np.cross(slide_W, [0.0, 0.0, 1.0])
        across /= np.linalg.norm(across)
        if (p_WH + across)[:2] @ (p_WH + across)[:2] > (p_WH - across)[:2] @ (p_WH - across)[:2]:
            across = -across
        half_extent = float(np.abs(across @ R_WP) @ self._handle_half_size)
        return p_WH + (half_extent + self._push_beside) * across

    def _CalcAffordance(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self.affordance(self._poses.Eval(context)))
