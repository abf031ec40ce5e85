"""Pickable kitchenware generated from parameters: mug, bowl, pot and bottle, each one free body.

Hollow shapes are rings of boxes around a cylinder bottom (a bowl is NOT a solid convex hull, so
fingers can close on its wall); the mug has a real handle loop, the pot two side handles, the
bottle is stacked cylinders. Frame O (= the body frame): origin at the centre of the bottom, z up;
the mug's handle points along -x_O (towards the robot at yaw 0), the pot's handles along +-y_O.
Where fingers close, grips are split into stacked pieces: Drake's point contact gives one contact
point per pair of geometries, and several points under each finger pad resist the object's
weight turning it in the grasp. Units: m, kg, kg/m^3.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ram_drake.tasks.objects.sdf_model import Box, Cylinder, Link, Part, Sphere
from ram_drake.tasks.objects.spec import PartSpec

MU = 0.8  # kitchenware on finger pads and table
BOTTOM = 0.005  # m, thickness of a hollow object's bottom
FOOT = 0.004  # m, radius of the spheres a bottle stands on


def ring(
    name: str,
    radius: float,
    wall: float,
    z0: float,
    z1: float,
    segments: int,
    density: float,
    rgba,
    angle0: float = 0.0,
) -> list[Part]:
    """A cylindrical wall (outer radius m, thickness m) from height z0 to z1 as `segments` boxes;
    segment 0 is centred on angle0 (rad about z from +x)."""
    r = radius - wall / 2
    width = 2 * radius * np.tan(np.pi / segments) * 1.02  # slight overlap: no gaps at the corners
    parts = []
    for k in range(segments):
        angle = angle0 + 2 * np.pi * k / segments
        parts.append(
            Part(
                f"{name}{k}",
                Box((wall, width, z1 - z0)),
                (r * np.cos(angle), r * np.sin(angle), (z0 + z1) / 2),
                density,
                tuple(rgba),
                rpy=(0.0, 0.0, angle),
                mu=MU,
            )
        )
    return parts


def _bottom(radius: float, density: float, rgba, thickness: float = BOTTOM) -> Part:
    return Part("bottom", Cylinder(radius, thickness), (0.0, 0.0, thickness / 2), density, tuple(rgba), mu=MU)


def loop_handle(
    name: str,
    radius: float,
    reach: float,
    width: float,
    z_bottom: float,
    z_top: float,
    angle: float,
    density: float,
    rgba,
) -> tuple[list[Part], PartSpec]:
    """A vertical handle loop on a wall of outer radius `radius` (m), pointing along `angle` (rad
    about z from +x): two stubs reaching `reach` m out at z_bottom and z_top and an outer bar in
    three pieces. The fingers close across its `width` (m, tangential). Returns the parts and the grip:
    a box around the outer bar, where fingers pinch a loop from both sides (its centre is the
    loop's empty middle), with its x axis pointing out along `angle` (closing along its y)."""
    bar = 0.01
    out = np.array([np.cos(angle), np.sin(angle), 0.0])
    rpy = (0.0, 0.0, angle)
    parts = [
        Part(
            f"{name}_{level}",
            Box((reach + 0.002, width, bar)),
            tuple(out * (radius + reach / 2 - 0.001) + [0, 0, z]),
            density,
            tuple(rgba),
            rpy=rpy,
            mu=MU,
        )
        for level, z in (("top", z_top), ("bottom", z_bottom))
    ]
    pieces = 4
    piece_h = (z_top - z_bottom - bar) / pieces
    for k in range(pieces):
        z = z_bottom + bar / 2 + (k + 0.5) * piece_h
        parts.append(
            Part(
                f"{name}_outer{k}",
                Box((bar, width, piece_h)),
                tuple(out * (radius + reach - bar / 2) + [0, 0, z]),
                density,
                tuple(rgba),
                rpy=rpy,
                mu=MU,
            )
        )
    center = out * (radius + reach - bar / 2) + [0.0, 0.0, (z_top + z_bottom) / 2]
    return parts, (center, (bar, width, z_top - z_bottom + bar), rpy)


def mug(p: dict[str, Any]) -> tuple[Link, PartSpec]:
    """Parameters: radius, height, wall (m), handle_reach (m beyond the wall), handle_width (m,
    across which the fingers close), handle_height (m), density (kg/m^3), rgba, handle_rgba.
    Grip: the handle loop, on -x_O."""
    R, H, t, density = p["radius"], p["height"], p["wall"], p["density"]
    parts = [_bottom(R - t / 2, density, p["rgba"])]
    parts += ring("wall", R, t, 0.0, H, 14, density, p["rgba"], angle0=np.pi)
    z_top = H - 0.015
    handle, (center, size, rpy) = loop_handle(
        "handle",
        R,
        p["handle_reach"],
        p["handle_width"],
        max(0.02, z_top - p["handle_height"]),
        z_top,
        np.pi,
        density,
        p["handle_rgba"],
    )
    return Link("mug", parts + handle), PartSpec(
        "mug", size, tuple(center), rpy, closing_axis=(0.0, 1.0, 0.0)
    )


def bowl(p: dict[str, Any]) -> tuple[Link, PartSpec]:
    """Parameters: radius, height, wall (m), density (kg/m^3), rgba. Grip: the rim facing -x_O."""
    R, H, t, density = p["radius"], p["height"], p["wall"], p["density"]
    mid = BOTTOM + 0.5 * (H - BOTTOM)
    parts = [_bottom(R - t / 2, density, p["rgba"])]
    parts += ring("wall_lower", R, t, 0.0, mid, 16, density, p["rgba"], angle0=np.pi)
    parts += ring("wall_upper", R, t, mid, H, 16, density, p["rgba"], angle0=np.pi)
    grip = PartSpec(
        "bowl",
        (t, 2 * R * np.tan(np.pi / 16), H - mid),
        (-(R - t / 2), 0.0, (mid + H) / 2),
        closing_axis=(1.0, 0.0, 0.0),  # across the wall
    )
    return Link("bowl", parts), grip


def pot(p: dict[str, Any]) -> tuple[Link, PartSpec]:
    """Parameters: radius, height, wall (m, also the bottom's thickness), handle_reach, handle_width,
    handle_height (m), density (kg/m^3), rgba, handle_rgba. Two side handle loops on +-y_O; grip:
    the one on +y_O."""
    R, H, t, density = p["radius"], p["height"], p["wall"], p["density"]
    parts = [_bottom(R - t / 2, density, p["rgba"], thickness=t)]
    parts += ring("wall", R, t, 0.0, H, 18, density, p["rgba"], angle0=np.pi / 2)
    z_top = H - 0.012
    grip = None
    for side, angle in (("left", np.pi / 2), ("right", -np.pi / 2)):
        handle, (center, size, rpy) = loop_handle(
            f"handle_{side}",
            R,
            p["handle_reach"],
            p["handle_width"],
            max(BOTTOM + 0.01, z_top - p["handle_height"]),  # the lower stub (0.01 m thick) clears the table
            z_top,
            angle,
            density,
            p["handle_rgba"],
        )
        parts += handle
        grip = grip or PartSpec("pot", size, tuple(center), rpy, closing_axis=(0.0, 1.0, 0.0))
    return Link("pot", parts), grip


def bottle(p: dict[str, Any]) -> tuple[Link, PartSpec]:
    """Parameters: radius, body_height, neck_radius, neck_height (m), density (kg/m^3 of the body:
    a part-filled bottle), rgba, cap_rgba. Grip: the neck (a top-down grasp of the body would put the
    neck and cap inside the palm), far above the centre of mass, so the bottle hangs steady."""
    R, h, density = p["radius"], p["body_height"], p["density"]
    shoulder = 0.025
    lift = 0.002  # the body clears the table; a ring of feet stands on it (a flat cylinder would rock
    # on Drake's single contact point)
    feet = [
        Part(
            f"foot{k}",
            Sphere(FOOT),
            ((R - FOOT) * np.cos(a), (R - FOOT) * np.sin(a), FOOT),
            density,
            tuple(p["rgba"]),
            mu=MU,
        )
        for k, a in enumerate(np.linspace(0.0, 2 * np.pi, 6, endpoint=False))
    ]
    parts = feet + [
        Part(
            "body_lower",
            Cylinder(R, h / 2 - lift),
            (0.0, 0.0, lift + (h / 2 - lift) / 2),
            density,
            tuple(p["rgba"]),
            mu=MU,
        ),
        Part("body_upper", Cylinder(R, h / 2), (0.0, 0.0, 3 * h / 4), density, tuple(p["rgba"]), mu=MU),
        Part(
            "shoulder",
            Cylinder(0.5 * (R + p["neck_radius"]), shoulder),
            (0.0, 0.0, h + shoulder / 2),
            300.0,
            tuple(p["rgba"]),
            mu=MU,
        ),
        Part(
            "neck",
            Cylinder(p["neck_radius"], p["neck_height"]),
            (0.0, 0.0, h + shoulder + p["neck_height"] / 2),
            300.0,
            tuple(p["rgba"]),
            mu=MU,
        ),
        Part(
            "cap",
            Cylinder(p["neck_radius"] + 0.002, 0.015),
            (0.0, 0.0, h + shoulder + p["neck_height"] + 0.0075),
            900.0,
            tuple(p["cap_rgba"]),
            mu=MU,
        ),
    ]
    r, neck = p["neck_radius"], p["neck_height"]
    grip = PartSpec(
        "bottle", (2 * r, 2 * r, neck), (0.0, 0.0, h + shoulder + neck / 2), closing_axis=(1.0, 0.0, 0.0)
    )
    return Link("bottle", parts), grip
