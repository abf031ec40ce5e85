"""The oracle affordance (simulation only): contact on the handle, direction from the object's joint.

It reads ground-truth body poses, so it is never part of RAM: it exists to test the control stack and
to give the benchmark an upper bound. Convention: "open" moves the object's joint towards larger
values (drawers slide out, doors swing open), "close" towards smaller ones; "pickup" lifts along +z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint
from pydrake.systems.framework import Context, LeafSystem

from ram_drake.control.grasp_planner import WorldAffordance


@dataclass(frozen=True)
class OracleTarget:
    """What the oracle needs to know of the task's object (from the task suite's object spec)."""

    model_instance: str  # model instance name in the plant
    handle_body: str  # body carrying the handle (or the graspable part)
    p_BC: np.ndarray  # contact point on the handle, in that body's frame (m)
    kind: str  # "open" | "close" | "pickup"
    joint: str | None = None  # the DoF of interest (None for pickup)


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
        if self._kind == "pickup":
            return WorldAffordance(p_WC, np.array([0.0, 0.0, 1.0]))
        X_WF = body_poses[int(self._parent_index)] @ self._X_PF
        sign = 1.0 if self._kind == "open" else -1.0
        if isinstance(self._joint, PrismaticJoint):
            direction_W = X_WF.rotation() @ self._joint.translation_axis()
        else:
            axis_W = X_WF.rotation() @ self._joint.revolute_axis()
            direction_W = np.cross(axis_W, p_WC - X_WF.translation())
        return WorldAffordance(p_WC, sign * direction_W)

    def _CalcAffordance(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self.affordance(self._poses.Eval(context)))
