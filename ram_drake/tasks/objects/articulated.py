"""Articulated furniture and appliances generated from parameters: drawer cabinets and hinged doors.

Every generator takes a parameter dict (sampled by ram_drake.tasks.objects.library) and returns the
links and joints of the model plus the JointSpec and handle PartSpec of its DoF of interest, all in
the object frame O of ram_drake.tasks.objects.spec (front at x_O = 0 facing -x_O, the body in
x_O in [0, depth], centred on y_O = 0, standing on z_O = 0). Link frames are translated, never
rotated, from O, so joint axes in a link frame are axes in O. Units: m, kg, rad.

The carcass is an open shell of panels (boxes), so an opened door or drawer reveals a real inside.
Positive joint motion opens: a drawer slides out along -x_O, a side door swings out towards -x_O,
a dishwasher door folds down towards the robot, a trashcan lid lifts at the front.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ram_drake.tasks.objects.handles import handle_parts
from ram_drake.tasks.objects.sdf_model import Box, Joint, Link, Part, link_mass_properties
from ram_drake.tasks.objects.spec import Alternative, JointSpec, PartSpec

PANEL = 0.015  # m, carcass panel thickness
WOOD = 600.0  # kg/m^3
BODY_MU = 0.5
CLEARANCE = 0.004  # m between a drawer and the carcass, and between neighbouring fronts
GRAVITY = 9.81  # m/s^2
KICK_PLATE = 0.04  # m: a bottom-hinged door's hinge height, so an open door clears the table


def _panel(name: str, size, xyz, rgba, density: float = WOOD) -> Part:
    return Part(name, Box(tuple(size)), tuple(xyz), density, tuple(rgba), mu=BODY_MU)


def carcass_parts(width: float, depth: float, height: float, rgba, open_side: str) -> list[Part]:
    """An open box of panels; `open_side` ("front" or "top") is left open."""
    t = PANEL
    parts = [
        _panel("bottom", (depth, width, t), (depth / 2, 0, t / 2), rgba),
        _panel("left", (depth, t, height), (depth / 2, width / 2 - t / 2, height / 2), rgba),
        _panel("right", (depth, t, height), (depth / 2, -width / 2 + t / 2, height / 2), rgba),
        _panel("back", (t, width, height), (depth - t / 2, 0, height / 2), rgba),
    ]
    if open_side == "front":
        parts.append(_panel("top", (depth, width, t), (depth / 2, 0, height - t / 2), rgba))
    else:
        parts.append(_panel("front", (t, width, height), (t / 2, 0, height / 2), rgba))
    return parts


def drawer_cabinet(
    p: dict[str, Any],
) -> tuple[list[Link], list[Joint], JointSpec, PartSpec, tuple[Alternative, ...]]:
    """A cabinet with p["num_drawers"] drawers stacked in equal slots; the target drawer is the DoF.

    The other drawers are returned as alternatives: "open the drawer" is done by opening any of them.
    Every drawer has the same travel, damping and Coulomb friction.

    Parameters: width, depth, height (m), num_drawers, target_drawer (0 = bottom), handle ("bar" |
    "knob"), handle_length (m), travel_fraction (of the drawer's depth), damping (N s/m), friction
    (N), body_rgba, front_rgba, handle_rgba.
    """
    W, D, H, n = p["width"], p["depth"], p["height"], p["num_drawers"]
    t = PANEL
    pitch = (H - t) / n  # slot pitch, the top panel's thickness excluded
    body = carcass_parts(W, D, H, p["body_rgba"], "front")
    for i in range(1, n):
        body.append(_panel(f"divider{i}", (D, W - 2 * t, t), (D / 2, 0, i * pitch + t / 2), p["body_rgba"]))
    links = [Link("body", body)]
    joints = []
    inner_w = W - 2 * t - 2 * CLEARANCE
    inner_d = D - t - 0.02
    travel = p["travel_fraction"] * inner_d
    target_spec = handle_spec = None
    alternatives: list[Alternative] = []
    for i in range(n):
        z0 = i * pitch + t  # top of the panel below the slot
        slot = pitch - t
        wall = 0.01
        tray_h = slot - 2 * CLEARANCE - 0.01
        front_h = pitch - CLEARANCE
        name = f"drawer{i}"
        parts = [
            _panel(
                "front", (0.018, W - CLEARANCE, front_h), (-0.009, 0, front_h / 2 - t / 2), p["front_rgba"]
            ),
            _panel(
                "tray_bottom",
                (inner_d, inner_w, wall),
                (inner_d / 2, 0, CLEARANCE + wall / 2),
                p["front_rgba"],
            ),
            _panel(
                "tray_back",
                (wall, inner_w, tray_h),
                (inner_d - wall / 2, 0, CLEARANCE + tray_h / 2),
                p["front_rgba"],
            ),
        ]
        for side, sign in (("tray_left", 1.0), ("tray_right", -1.0)):
            parts.append(
                _panel(
                    side,
                    (inner_d, wall, tray_h),
                    (inner_d / 2, sign * (inner_w / 2 - wall / 2), CLEARANCE + tray_h / 2),
                    p["front_rgba"],
                )
            )
        handle, spec = handle_parts(
            name,
            (0.0, 0.0, z0),
            p["handle"],
            (-0.018, 0.0, front_h / 2 - t / 2),
            (-1, 0, 0),
            (0, 1, 0),
            p["handle_length"],
            p["handle_rgba"],
        )
        links.append(Link(name, parts + handle, xyz=(0.0, 0.0, z0)))
        joints.append(
            Joint(f"{name}_slide", "prismatic", "body", name, (-1, 0, 0), 0.0, travel, p["damping"])
        )
        joint_spec = JointSpec(
            f"{name}_slide",
            "prismatic",
            (-1.0, 0.0, 0.0),
            (0.0, 0.0, z0),
            0.0,
            travel,
            p["damping"],
            p["friction"],
        )
        if i == p["target_drawer"]:
            target_spec, handle_spec = joint_spec, spec
        else:
            alternatives.append(Alternative(joint_spec, spec))
    return links, joints, target_spec, handle_spec, tuple(alternatives)


HINGES = ("left", "right", "bottom", "back")


def hinged_box(
    p: dict[str, Any],
) -> tuple[list[Link], list[Joint], JointSpec, PartSpec, tuple[Alternative, ...]]:
    """A box with one hinged door: side-hinged (cabinet, microwave, refrigerator), bottom-hinged
    (dishwasher) or a lid hinged at the back (trashcan).

    Parameters: width, depth, height (m); hinge ("left" | "right" as seen by the robot, "bottom",
    "back" for a lid); door_width_fraction (side-hinged doors may leave a control panel, as on a
    microwave); door_thickness (m), door_density (kg/m^3); handle ("bar" | "knob"), handle_length
    (m), handle_along (the handle's position along the door's free edge, 0..1), handle_inset (m from
    the free edge); range (rad), damping (N m s/rad), friction (N m); counterbalance (bottom
    hinge only: the fraction of the door's weight torque its spring carries); body_rgba, door_rgba,
    handle_rgba.
    """
    W, D, H, hinge = p["width"], p["depth"], p["height"], p["hinge"]
    if hinge not in HINGES:
        raise ValueError(f"hinge {hinge!r} is not one of {HINGES}")
    td, inset = p["door_thickness"], p["handle_inset"]
    lid = hinge == "back"
    body = carcass_parts(W, D, H, p["body_rgba"], "top" if lid else "front")
    if hinge in ("left", "right"):
        Wd = W * p["door_width_fraction"]
        Hd = H - CLEARANCE
        sign = 1.0 if hinge == "left" else -1.0  # the hinge's side of y_O
        panel_w = W - Wd
        if panel_w > 0.01:  # a control panel beside the door
            body.append(
                _panel(
                    "control_panel",
                    (0.02, panel_w, H),
                    (-0.01, -sign * (W / 2 - panel_w / 2), H / 2),
                    p["door_rgba"],
                )
            )
        hinge_O = (-td, sign * W / 2, CLEARANCE / 2)
        axis = (0.0, 0.0, -sign)
        door = [
            _panel("door", (td, Wd, Hd), (td / 2, -sign * Wd / 2, Hd / 2), p["door_rgba"], p["door_density"])
        ]
        along = (0.0, 0.0, 1.0)
        grip_point = (0.0, -sign * (Wd - inset), p["handle_along"] * Hd)
        normal = (-1.0, 0.0, 0.0)
    elif hinge == "bottom":
        Hd = H - KICK_PLATE - CLEARANCE
        body.append(_panel("kick_plate", (0.02, W, KICK_PLATE), (-0.01, 0, KICK_PLATE / 2), p["body_rgba"]))
        hinge_O = (-td, 0.0, KICK_PLATE)
        axis = (0.0, -1.0, 0.0)
        door = [_panel("door", (td, W, Hd), (td / 2, 0, Hd / 2), p["door_rgba"], p["door_density"])]
        along = (0.0, 1.0, 0.0)
        grip_point = (0.0, (p["handle_along"] - 0.5) * W, Hd - inset)
        normal = (-1.0, 0.0, 0.0)
    else:
        Dl = D + 0.01
        hinge_O = (D, 0.0, H)
        axis = (0.0, 1.0, 0.0)
        door = [_panel("door", (Dl, W + 0.01, td), (-Dl / 2, 0, td / 2), p["door_rgba"], p["door_density"])]
        along = (0.0, 1.0, 0.0)
        grip_point = (-Dl + inset, (p["handle_along"] - 0.5) * W, td)
        normal = (0.0, 0.0, 1.0)
    handle, handle_spec = handle_parts(
        "door", hinge_O, p["handle"], grip_point, normal, along, p["handle_length"], p["handle_rgba"]
    )
    stiffness = 0.0
    if hinge == "bottom":
        # A dishwasher door's counterbalance spring carries most of its weight, so the door stays
        # about where it is left (the rest is for the hinge friction): k = fraction * m g |p_JScm|.
        mass, p_JScm, _ = link_mass_properties(door + handle)
        stiffness = p["counterbalance"] * mass * GRAVITY * float(np.linalg.norm(p_JScm))
    links = [Link("body", body), Link("door", door + handle, xyz=hinge_O)]
    joints = [
        Joint(
            "door_hinge",
            "revolute",
            "body",
            "door",
            axis,
            0.0,
            p["range"],
            p["damping"],
            spring_stiffness=stiffness,
        )
    ]
    spec = JointSpec("door_hinge", "revolute", axis, hinge_O, 0.0, p["range"], p["damping"], p["friction"])
    return links, joints, spec, handle_spec, ()
