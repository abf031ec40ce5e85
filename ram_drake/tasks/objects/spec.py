"""What the task suite knows about an object: its model file, DoF of interest and handle geometry.

The same description serves the generated objects and user-supplied SDF/URDF assets (it is the
`object:` section of a task spec YAML, see ram_drake.tasks.user_tasks).

Object frame O: origin on the table top, x_O pointing from the object's front INTO the object (an
object at yaw 0 faces the robot, which looks along +x), z_O up. Articulated objects are welded to
the world at X_WO; pickable objects are free bodies whose base body starts at X_WO.
"""

from __future__ import annotations

import dataclasses as dc
from typing import Any

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from ram_drake.fields import check_fields

JOINT_TYPES = ("prismatic", "revolute")
# Angles are in radians: one beyond a full turn was almost surely written in degrees.
MAX_ANGLE_RAD = 2 * np.pi


class ObjectSpecError(ValueError):
    """An object description is incomplete or inconsistent; the message names the field."""


@dc.dataclass(frozen=True)
class JointSpec:
    """The object's DoF of interest, with its axis and a point on it in the object frame O.

    q = lower is closed, q = upper fully open. Units: m (prismatic) or rad (revolute); damping
    N s/m or N m s/rad; friction is a Coulomb force (N) or torque (N m) that Drake's joints lack and
    the station applies (scenario.joint_frictions).
    """

    name: str
    type: str
    axis_O: tuple[float, float, float]
    origin_O: tuple[float, float, float]
    lower: float
    upper: float
    damping: float = 0.0
    friction: float = 0.0

    @property
    def range(self) -> float:
        return self.upper - self.lower


@dc.dataclass(frozen=True)
class PartSpec:
    """A box around the handle (or graspable part): its size (m) and pose X_BP in body B's frame.

    p_OB is where body B's frame sits in the object frame O when the DoF is closed (q = 0); B's
    axes are then parallel to O's. It lets ObjectSpec.handle_pose_in_world() place the handle
    without a simulator. closing_axis (in P) is the direction a parallel gripper's fingers close
    along to hold the part: across a bar's section, a loop's width, a rim's wall.
    """

    body: str
    size: tuple[float, float, float]
    translation: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad
    p_OB: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
    closing_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)  # unit vector in P

    def X_BP(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(*self.rpy), np.array(self.translation))


@dc.dataclass(frozen=True)
class Alternative:
    """Another DoF of the object whose opening also does the task, with its handle: the other drawers
    of a chest of drawers for "open the drawer". It has the same kind and range as the main joint."""

    joint: JointSpec
    handle: PartSpec


@dc.dataclass(frozen=True)
class ObjectDescription:
    """One object model: where its file is and what the task suite needs to know about it."""

    category: str  # "drawer", "cabinet", ..., "mug"
    file: str  # a URL Drake's parser resolves: file:///abs/path.sdf or package://...
    base_body: str  # welded to the world (articulated) or free (pickable)
    fixed: bool  # True: welded at X_WO; False: a free body resting on the table
    joint: JointSpec | None  # the DoF of interest; None for pickable objects
    handle: PartSpec  # the handle or graspable part
    footprint_radius: float  # m, radius of a circle around the object's footprint about O
    parameters: dict[str, Any] = dc.field(default_factory=dict)  # generator parameters, if generated
    alternatives: tuple[Alternative, ...] = ()  # other DoFs that count for Open tasks (see Alternative)

    def to_dict(self) -> dict[str, Any]:
        return _plain(dc.asdict(self))

    @staticmethod
    def from_dict(data: dict[str, Any], where: str = "object") -> ObjectDescription:
        """Build from the YAML `object:` mapping; raises ObjectSpecError naming a bad field."""
        required = ("category", "file", "base_body", "handle")
        known = [f.name for f in dc.fields(ObjectDescription)]
        check_fields(data, required, known, where, ObjectSpecError)
        joint = data.get("joint")
        if joint is not None:
            joint = _joint(joint, f"{where}.joint")
        handle = _handle(data["handle"], f"{where}.handle")
        alternatives = data.get("alternatives", [])
        if not isinstance(alternatives, (list, tuple)):
            raise ObjectSpecError(f"{where}.alternatives: expected a list, got {alternatives!r}")
        if alternatives and joint is None:
            raise ObjectSpecError(f"{where}.alternatives: an object without a joint has no alternatives")
        alternatives = tuple(
            _alternative(a, joint, f"{where}.alternatives[{k}]") for k, a in enumerate(alternatives)
        )
        fixed = data.get("fixed", joint is not None)
        if not isinstance(fixed, bool):
            raise ObjectSpecError(f"{where}.fixed: {fixed!r} is not true or false")
        parameters = data.get("parameters", {})
        if not isinstance(parameters, dict):
            raise ObjectSpecError(f"{where}.parameters: expected a mapping, got {parameters!r}")
        footprint_radius = as_number(data.get("footprint_radius", 0.1), f"{where}.footprint_radius")
        if footprint_radius <= 0:
            raise ObjectSpecError(f"{where}.footprint_radius: {footprint_radius} must be positive")
        return ObjectDescription(
            category=str(data["category"]),
            file=str(data["file"]),
            base_body=str(data["base_body"]),
            fixed=fixed,
            joint=joint,
            handle=handle,
            footprint_radius=footprint_radius,
            parameters=dict(parameters),
            alternatives=alternatives,
        )


def _joint(data: Any, where: str) -> JointSpec:
    joint = _build(JointSpec, data, where)
    if joint.type not in JOINT_TYPES:
        raise ObjectSpecError(f"{where}.type: {joint.type!r} is not one of {JOINT_TYPES}")
    if not joint.upper > joint.lower:
        raise ObjectSpecError(f"{where}: upper ({joint.upper}) must exceed lower ({joint.lower})")
    for name in ("damping", "friction"):
        if getattr(joint, name) < 0:
            raise ObjectSpecError(f"{where}.{name}: {getattr(joint, name)} is negative")
    if joint.type == "revolute":
        _check_radians({"lower": joint.lower, "upper": joint.upper}, where)
    return dc.replace(joint, axis_O=_unit(joint.axis_O, f"{where}.axis_O"))


def _handle(data: Any, where: str) -> PartSpec:
    handle = _build(PartSpec, data, where)
    if min(handle.size) <= 0:
        raise ObjectSpecError(f"{where}.size: {list(handle.size)} must be positive")
    _check_radians({f"rpy[{i}]": angle for i, angle in enumerate(handle.rpy)}, where)
    return dc.replace(handle, closing_axis=_unit(handle.closing_axis, f"{where}.closing_axis"))


def _alternative(data: Any, main: JointSpec, where: str) -> Alternative:
    check_fields(data, ("joint", "handle"), (), where, ObjectSpecError)
    joint = _joint(data["joint"], f"{where}.joint")
    if (joint.type, joint.lower, joint.upper) != (main.type, main.lower, main.upper):
        raise ObjectSpecError(
            f"{where}.joint: an alternative needs the main joint's type and range "
            f"({main.type}, {main.lower}..{main.upper}), got ({joint.type}, {joint.lower}..{joint.upper})"
        )
    return Alternative(joint, _handle(data["handle"], f"{where}.handle"))


@dc.dataclass(frozen=True)
class ObjectSpec:
    """An object placed in an episode: its description, model instance name and pose X_WO."""

    model_instance: str
    description: ObjectDescription
    X_WO: RigidTransform

    @property
    def category(self) -> str:
        return self.description.category

    @property
    def joint(self) -> JointSpec | None:
        return self.description.joint

    @property
    def handle(self) -> PartSpec:
        return self.description.handle

    @property
    def alternatives(self) -> tuple[Alternative, ...]:
        return self.description.alternatives

    @property
    def joint_axis_W(self) -> np.ndarray | None:
        """Unit axis of the DoF of interest in world; positive motion opens."""
        if self.joint is None:
            return None
        axis = self.X_WO.rotation().multiply(np.array(self.joint.axis_O, dtype=float))
        return axis / np.linalg.norm(axis)

    @property
    def joint_origin_W(self) -> np.ndarray | None:
        """A point on the joint axis in world (m): the hinge line of a door, a point on a drawer's slide."""
        if self.joint is None:
            return None
        return self.X_WO.multiply(np.array(self.joint.origin_O, dtype=float))

    def handle_pose_in_world(self, q: float = 0.0) -> RigidTransform:
        """X_WP: the handle box's pose in world with the DoF of interest at q (m or rad), from the
        description alone (for a pickable object: where it rests at X_WO; q is ignored)."""
        p_OB = np.array(self.handle.p_OB, dtype=float)
        X_OB = RigidTransform(p_OB)
        if self.joint is not None and self.joint.type == "prismatic":
            X_OB = RigidTransform(p_OB + q * np.array(self.joint.axis_O, dtype=float))
        elif self.joint is not None:
            origin = np.array(self.joint.origin_O, dtype=float)
            R = RotationMatrix(AngleAxis(q, np.array(self.joint.axis_O, dtype=float)))
            X_OB = RigidTransform(R, origin + R.multiply(p_OB - origin))
        return self.X_WO @ X_OB @ self.handle.X_BP()


def _build(cls, data: Any, where: str):
    """A JointSpec or PartSpec from a mapping: str fields as strings, 3-vectors as 3 numbers, the
    rest as numbers; ObjectSpecError names a field of the wrong shape."""
    fields = {f.name: f for f in dc.fields(cls)}
    required = [n for n, f in fields.items() if f.default is dc.MISSING]
    check_fields(data, required, fields, where, ObjectSpecError)
    values = {}
    for name, value in data.items():
        kind = str(fields[name].type)
        if kind == "str":
            values[name] = str(value)
        elif kind.startswith("tuple"):
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                raise ObjectSpecError(f"{where}.{name}: {value!r} is invalid (expected 3 numbers)")
            values[name] = tuple(as_number(v, f"{where}.{name}") for v in value)
        else:
            values[name] = as_number(value, f"{where}.{name}")
    return cls(**values)


def _check_radians(angles: dict[str, float], where: str) -> None:
    """Angles in radians; one beyond a full turn looks like degrees (ObjectSpecError says so)."""
    for name, angle in angles.items():
        if abs(angle) > MAX_ANGLE_RAD + 1e-9:
            raise ObjectSpecError(
                f"{where}.{name}: {angle:g} looks like degrees; angles here are in radians "
                f"({angle:g} deg = {np.radians(angle):.4f} rad)"
            )


def as_number(value: Any, where: str) -> float:
    """A finite number (YAML reads 1e-3 as a string: numeric strings count; booleans do not);
    ObjectSpecError naming the field otherwise."""
    try:
        number = float(value) if not isinstance(value, (bool, list, tuple, dict)) else None
    except (TypeError, ValueError):
        number = None
    if number is None or not np.isfinite(number):
        raise ObjectSpecError(f"{where}: {value!r} is invalid (expected a number)")
    return number


def _unit(vector: tuple[float, float, float], where: str) -> tuple[float, float, float]:
    """The vector if it has unit length (to 1e-3, then normalised); ObjectSpecError otherwise."""
    norm = float(np.linalg.norm(vector))
    if abs(norm - 1.0) > 1e-3:
        raise ObjectSpecError(f"{where}: {list(vector)} is not a unit vector (its length is {norm:.4g})")
    return tuple(float(v) / norm for v in vector)


def _plain(value: Any) -> Any:
    """Tuples -> lists, numpy scalars -> floats: a structure yaml.safe_dump and json accept."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
