"""Success predicates on the DoF of interest, and the monitor an episode runner updates as it runs.

The DoF of interest is the target's joint position (m or rad, 0 = closed) for Open and Close
tasks, and the rise of the object's centre of mass above its rest height (m) for Pickup tasks.
An episode also fails, for good, when the robot leaves its joint limits or exceeds its torque
limits (ram_drake.panda), whatever the object does afterwards.
"""

from __future__ import annotations

import dataclasses as dc
import math
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from ram_drake import panda

JOINT_LIMIT_TOLERANCE = 0.01  # rad (arm) / m (fingers): what the discrete solver may overshoot a limit by
ARM_INSTANCE = "panda"
HAND_INSTANCE = "hand"


@dc.dataclass(frozen=True)
class SuccessPredicate:
    """`value >= limit` (at_least) or `value <= limit` (at most), held for hold_time seconds.

    value and limit are in the DoF's unit: m (prismatic, lift height) or rad (revolute).
    """

    limit: float
    at_least: bool
    hold_time: float = 0.0  # s the predicate must hold without interruption

    def holds(self, value: float) -> bool:
        return value >= self.limit if self.at_least else value <= self.limit

    def describe(self, unit: str) -> str:
        value = math.degrees(self.limit) if unit == "rad" else self.limit
        shown_unit = "deg" if unit == "rad" else unit
        text = f"{'>=' if self.at_least else '<='} {value:.3g} {shown_unit}"
        return text + (f" held {self.hold_time:g} s" if self.hold_time > 0 else "")


@dc.dataclass(frozen=True)
class MonitorSummary:
    """What a SuccessMonitor concluded (to_dict: its JSON form)."""

    success: bool
    failed: bool  # a robot limit was broken
    failure_reason: str | None
    dof_value: float | None  # the DoF of interest at the last update (m or deg, dof_unit)
    best_dof_value: float | None
    dof_unit: str
    joint: str | None  # the joint read, or None for a pickup's height
    success_time_s: float | None
    last_update_s: float | None
    criterion: str  # the success predicate, in words

    def to_dict(self) -> dict[str, Any]:
        return dc.asdict(self)


class SuccessMonitor:
    """Watches one episode: call update() at every step (or every few) of the simulation.

    monitor.update(t, plant, plant_context[, arm_torque]) -> success so far
    monitor.success, monitor.failed (a robot limit was broken), monitor.dof_value, monitor.summary()

    For Pickup the rest height is the centre of mass height at the first update: call it once at
    t = 0, before the robot touches the object.
    """

    def __init__(
        self,
        predicate: SuccessPredicate,
        model_instance: str,
        joint_name: str | None,
        unit: str,
        alternative_joints: tuple[str, ...] = (),
    ):
        """joint_name: the DoF of interest (None: the lift height of the object); alternative_joints:
        joints of the same instance, kind and range that count as well (any drawer opened), the
        DoF's value is then the one furthest towards the predicate's limit."""
        self.predicate = predicate
        self.model_instance = model_instance
        self.joint_name = joint_name
        self.joint_names = () if joint_name is None else (joint_name, *alternative_joints)
        self.joint = joint_name  # the joint whose value dof_value is (main or alternative)
        self.unit = unit
        self.success = False
        self.failed = False
        self.failure_reason: str | None = None
        self.dof_value: float | None = None
        self.best_dof_value: float | None = None
        self.success_time: float | None = None
        self._rest_height: float | None = None
        self._holding_since: float | None = None
        self._last_time: float | None = None

    def update(
        self, t: float, plant: MultibodyPlant, plant_context: Context, arm_torque: np.ndarray | None = None
    ) -> bool:
        """Read the DoF of interest (and the robot's limits) from the plant's state at time t (s).

        arm_torque: the arm's applied joint torques (Nm), e.g. the station's panda.torque_measured,
        checked against tau_max when given.
        """
        self._last_time = t
        self._check_robot(plant, plant_context, arm_torque)
        instance = plant.GetModelInstanceByName(self.model_instance)
        if self.joint_names:
            values = [
                float(plant.GetJointByName(name, instance).GetOnePosition(plant_context))
                for name in self.joint_names
            ]
            best = int(np.argmax(values) if self.predicate.at_least else np.argmin(values))
            self.joint, self.dof_value = self.joint_names[best], values[best]
        else:
            height = float(plant.CalcCenterOfMassPositionInWorld(plant_context, [instance])[2])
            if self._rest_height is None:
                self._rest_height = height
            self.dof_value = height - self._rest_height
        if self.best_dof_value is None:
            self.best_dof_value = self.dof_value
        elif self.predicate.at_least:
            self.best_dof_value = max(self.best_dof_value, self.dof_value)
        else:
            self.best_dof_value = min(self.best_dof_value, self.dof_value)
        if self.failed or self.success:
            return self.success
        if self.predicate.holds(self.dof_value):
            if self._holding_since is None:
                self._holding_since = t
            if t - self._holding_since >= self.predicate.hold_time:
                self.success = True
                self.success_time = t
        else:
            self._holding_since = None
        return self.success

    def _check_robot(
        self, plant: MultibodyPlant, plant_context: Context, arm_torque: np.ndarray | None
    ) -> None:
        if self.failed:
            return
        if plant.HasModelInstanceNamed(ARM_INSTANCE):
            q = plant.GetPositions(plant_context, plant.GetModelInstanceByName(ARM_INSTANCE))
            outside = (q < panda.Q_MIN - JOINT_LIMIT_TOLERANCE) | (q > panda.Q_MAX + JOINT_LIMIT_TOLERANCE)
            if outside.any():
                joint = int(np.argmax(outside)) + 1
                self._fail(f"panda_joint{joint} at {q[joint - 1]:.3f} rad is outside its limits")
        if plant.HasModelInstanceNamed(HAND_INSTANCE):
            fingers = plant.GetPositions(plant_context, plant.GetModelInstanceByName(HAND_INSTANCE))
            if np.any(fingers < -JOINT_LIMIT_TOLERANCE) or np.any(
                fingers > panda.FINGER_TRAVEL + JOINT_LIMIT_TOLERANCE
            ):
                self._fail(
                    f"finger positions {np.round(fingers, 4).tolist()} m are outside 0..{panda.FINGER_TRAVEL}"
                )
        if arm_torque is not None:
            over = np.abs(np.asarray(arm_torque, dtype=float)) > panda.TAU_MAX * (1 + 1e-6)
            if over.any():
                joint = int(np.argmax(over)) + 1
                self._fail(f"panda_joint{joint} torque {arm_torque[joint - 1]:.1f} Nm exceeds tau_max")

    def _fail(self, reason: str) -> None:
        if not self.failed and not self.success:
            self.failed = True
            self.failure_reason = reason

    def summary(self) -> MonitorSummary:
        return MonitorSummary(
            success=bool(self.success),
            failed=bool(self.failed),
            failure_reason=self.failure_reason,
            dof_value=_float_or_none(self.dof_value),
            best_dof_value=_float_or_none(self.best_dof_value),
            dof_unit=self.unit,
            joint=self.joint,
            success_time_s=_float_or_none(self.success_time),
            last_update_s=_float_or_none(self._last_time),
            criterion=self.predicate.describe(self.unit),
        )


def _float_or_none(value) -> float | None:
    """A numpy or Python number as a float (None stays None), for the JSON form."""
    return None if value is None else float(value)
