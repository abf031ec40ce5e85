"""Handles a parallel gripper can close on: a bar on two posts, or a knob on a stem.

A handle is mounted on a flat face at point p (in the link frame L) whose outward normal is an
axis-aligned unit vector n; a bar runs along the axis-aligned unit vector a. The gripper closes
across the bar's 14 mm section or the knob's 30 mm width, both well inside the Panda hand's 80 mm.
"""

from __future__ import annotations

import numpy as np

from ram_drake.tasks.objects.sdf_model import RGBA, Box, Part
from ram_drake.tasks.objects.spec import PartSpec

BAR_SECTION = 0.014  # m, square cross-section of a bar handle
POST_SECTION = 0.012  # m
KNOB_SIZE = (0.022, 0.03, 0.03)  # m: depth along n, then the two widths
HANDLE_GAP = 0.035  # m between the face and the back of the grip: room for the fingers
HANDLE_DENSITY = 2700.0  # kg/m^3, aluminium
HANDLE_MU = 1.0
HANDLE_TYPES = ("bar", "knob")


def _size(n: np.ndarray, a: np.ndarray, along_n: float, along_a: float, across: float) -> tuple:
    size = np.full(3, across)
    size[np.argmax(np.abs(n))] = along_n
    size[np.argmax(np.abs(a))] = along_a
    return tuple(float(s) for s in size)


def handle_parts(
    body: str,
    p_OB: tuple[float, float, float],
    kind: str,
    p_LF: tuple[float, float, float],
    n_L: tuple[float, float, float],
    a_L: tuple[float, float, float],
    length: float,
    rgba: RGBA,
) -> tuple[list[Part], PartSpec]:
    """Parts of a handle on `body` and the PartSpec of its grip (the bar or the knob).

    p_OB: the body's frame in the object frame O when closed (m); p_LF: a point on the face (m,
    link frame); n_L: the face's outward normal; a_L: the bar's direction (ignored for a knob);
    length: the bar's length (m).
    """
    if kind not in HANDLE_TYPES:
        raise ValueError(f"handle type {kind!r} is not one of {HANDLE_TYPES}")
    p, n, a = (np.array(v, dtype=float) for v in (p_LF, n_L, a_L))
    if kind == "knob":
        depth = KNOB_SIZE[0]
        grip_center = p + n * (HANDLE_GAP + depth / 2)
        grip = Box(_size(n, a, depth, KNOB_SIZE[1], KNOB_SIZE[2]))
        stem = Box(_size(n, a, HANDLE_GAP, POST_SECTION, POST_SECTION))
        parts = [Part("handle_stem", stem, tuple(p + n * HANDLE_GAP / 2), HANDLE_DENSITY, rgba, mu=HANDLE_MU)]
    else:
        grip_center = p + n * (HANDLE_GAP + BAR_SECTION / 2)
        grip = Box(_size(n, a, BAR_SECTION, length, BAR_SECTION))
        post = Box(_size(n, a, HANDLE_GAP, POST_SECTION, POST_SECTION))
        offset = a * (length / 2 - POST_SECTION)
        parts = [
            Part(
                f"handle_post{i}",
                post,
                tuple(p + n * HANDLE_GAP / 2 + s * offset),
                HANDLE_DENSITY,
                rgba,
                mu=HANDLE_MU,
            )
            for i, s in enumerate((-1.0, 1.0))
        ]
    parts.append(Part("handle_grip", grip, tuple(grip_center), HANDLE_DENSITY, rgba, mu=HANDLE_MU))
    # Fingers close across the bar's section (n x a), or across the knob, horizontally when they can.
    across = np.cross(n, a) if kind == "bar" else np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(across) < 1e-9:  # a knob on a horizontal face (a lid): close along a
        across = a
    spec = PartSpec(
        body=body,
        size=grip.size,
        translation=tuple(float(c) for c in grip_center),
        p_OB=p_OB,
        closing_axis=tuple(float(c) for c in np.abs(across)),
    )
    return parts, spec
