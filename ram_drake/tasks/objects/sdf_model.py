"""A small SDFormat writer for objects built from primitives, with mass and inertia from density.

Each link is a set of parts (boxes, cylinders, spheres), each with its own pose in the link frame,
colour and density; the link's mass, centre of mass and rotational inertia are the exact sums over
its parts (parallel-axis theorem), so every generated inertia is physically valid. Collision
geometry is the same primitives (friendly to Drake's point contact). Units: m, kg, kg/m^3, rad.
"""

from __future__ import annotations

import dataclasses as dc
from xml.sax.saxutils import escape

import numpy as np
from pydrake.math import RollPitchYaw

Vec3 = tuple[float, float, float]
RGBA = tuple[float, float, float, float]


@dc.dataclass(frozen=True)
class Box:
    size: Vec3  # m, full extents along the part's x, y, z


@dc.dataclass(frozen=True)
class Cylinder:
    radius: float  # m
    length: float  # m, along the part's z axis


@dc.dataclass(frozen=True)
class Sphere:
    radius: float  # m


Shape = Box | Cylinder | Sphere


@dc.dataclass(frozen=True)
class Part:
    """One primitive of a link: pose of its centre in the link frame L (translation m, rpy rad)."""

    name: str
    shape: Shape
    xyz: Vec3
    density: float  # kg/m^3
    rgba: RGBA
    rpy: Vec3 = (0.0, 0.0, 0.0)
    mu: float = 0.6  # Coulomb friction (static = dynamic) of its collision geometry
    collision: bool = True


@dc.dataclass
class Link:
    """A rigid body; `xyz` places its frame L in the model frame (links are never rotated)."""

    name: str
    parts: list[Part]
    xyz: Vec3 = (0.0, 0.0, 0.0)


@dc.dataclass(frozen=True)
class Joint:
    """A one-DoF joint whose frame is the child link's frame L; axis expressed in L (= the model frame).

    Limits are m (prismatic) or rad (revolute); damping N s/m or N m s/rad.
    """

    name: str
    type: str  # "prismatic" | "revolute"
    parent: str
    child: str
    axis: Vec3
    lower: float
    upper: float
    damping: float
    effort: float = 1000.0  # N or N m; the joints are not actuated
    spring_stiffness: float = 0.0  # N/m or N m/rad, pulling towards q = 0 (Drake adds a joint spring)


def shape_volume(shape: Shape) -> float:
    """Volume in m^3."""
    if isinstance(shape, Box):
        return float(np.prod(shape.size))
    if isinstance(shape, Cylinder):
        return float(np.pi * shape.radius**2 * shape.length)
    return float(4.0 / 3.0 * np.pi * shape.radius**3)


def _unit_inertia(shape: Shape) -> np.ndarray:
    """Rotational inertia per unit mass about the shape's centre, in the shape's frame (m^2)."""
    if isinstance(shape, Box):
        x, y, z = np.square(shape.size)
        return np.diag([y + z, x + z, x + y]) / 12.0
    if isinstance(shape, Cylinder):
        r2, h2 = shape.radius**2, shape.length**2
        side = (3 * r2 + h2) / 12.0
        return np.diag([side, side, r2 / 2.0])
    return np.eye(3) * 0.4 * shape.radius**2


def link_mass_properties(parts: list[Part]) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, p_LScm m, I_SScm_L kg m^2): the link's mass, centre of mass and inertia about it."""
    masses = [p.density * shape_volume(p.shape) for p in parts]
    mass = float(sum(masses))
    if mass <= 0.0:
        raise ValueError("a link needs at least one part with positive density and volume")
    com = sum(m * np.array(p.xyz) for m, p in zip(masses, parts, strict=True)) / mass
    inertia = np.zeros((3, 3))
    for m, p in zip(masses, parts, strict=True):
        R = RollPitchYaw(*p.rpy).ToRotationMatrix().matrix()
        d = np.array(p.xyz) - com
        inertia += m * (R @ _unit_inertia(p.shape) @ R.T) + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _geometry_xml(shape: Shape) -> str:
    if isinstance(shape, Box):
        return f"<box><size>{_fmt(shape.size)}</size></box>"
    if isinstance(shape, Cylinder):
        return f"<cylinder><radius>{shape.radius:.6g}</radius><length>{shape.length:.6g}</length></cylinder>"
    return f"<sphere><radius>{shape.radius:.6g}</radius></sphere>"


def _link_xml(link: Link) -> str:
    mass, com, inertia = link_mass_properties(link.parts)
    lines = [
        f'    <link name="{link.name}">',
        f'      <pose relative_to="__model__">{_fmt(link.xyz)} 0 0 0</pose>',
        "      <inertial>",
        f"        <pose>{_fmt(com)} 0 0 0</pose>",
        f"        <mass>{mass:.6g}</mass>",
        "        <inertia>"
        f"<ixx>{inertia[0, 0]:.6g}</ixx><iyy>{inertia[1, 1]:.6g}</iyy><izz>{inertia[2, 2]:.6g}</izz>"
        f"<ixy>{inertia[0, 1]:.6g}</ixy><ixz>{inertia[0, 2]:.6g}</ixz><iyz>{inertia[1, 2]:.6g}</iyz>"
        "</inertia>",
        "      </inertial>",
    ]
    for part in link.parts:
        pose = f"<pose>{_fmt(part.xyz)} {_fmt(part.rpy)}</pose>"
        geometry = f"<geometry>{_geometry_xml(part.shape)}</geometry>"
        lines.append(
            f'      <visual name="{part.name}_visual">{pose}{geometry}'
            f"<material><diffuse>{_fmt(part.rgba)}</diffuse></material></visual>"
        )
        if part.collision:
            lines.append(
                f'      <collision name="{part.name}_collision">{pose}{geometry}'
                f"<drake:proximity_properties><drake:mu_dynamic>{part.mu:.6g}</drake:mu_dynamic>"
                f"<drake:mu_static>{part.mu:.6g}</drake:mu_static></drake:proximity_properties>"
                "</collision>"
            )
    lines.append("    </link>")
    return "\n".join(lines)


def _joint_xml(joint: Joint) -> str:
    return "\n".join(
        [
            f'    <joint name="{joint.name}" type="{joint.type}">',
            f"      <parent>{joint.parent}</parent>",
            f"      <child>{joint.child}</child>",
            "      <axis>",
            f"        <xyz>{_fmt(joint.axis)}</xyz>",
            f"        <limit><lower>{joint.lower:.6g}</lower><upper>{joint.upper:.6g}</upper>"
            f"<effort>{joint.effort:.6g}</effort></limit>",
            f"        <dynamics><damping>{joint.damping:.6g}</damping>"
            + (
                f"<spring_reference>0</spring_reference><spring_stiffness>{joint.spring_stiffness:.6g}"
                "</spring_stiffness>"
                if joint.spring_stiffness > 0
                else ""
            )
            + "</dynamics>",
            "      </axis>",
            "    </joint>",
        ]
    )


def model_sdf(name: str, links: list[Link], joints: list[Joint], comment: str) -> str:
    """SDFormat 1.9 text of one model. All of the model's links ignore collisions among themselves
    (the joints and their limits keep the parts apart); every other collision is kept."""
    body = [_link_xml(link) for link in links] + [_joint_xml(joint) for joint in joints]
    if len(links) > 1:
        members = "".join(f"<drake:member>{link.name}</drake:member>" for link in links)
        body.append(
            f'    <drake:collision_filter_group name="{name}_self">{members}'
            f"<drake:ignored_collision_filter_group>{name}_self</drake:ignored_collision_filter_group>"
            "</drake:collision_filter_group>"
        )
    return "\n".join(
        [
            '<?xml version="1.0"?>',
            f"<!-- {escape(comment)} -->",
            '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">',
            f'  <model name="{name}">',
            *body,
            "  </model>",
            "</sdf>",
            "",
        ]
    )
