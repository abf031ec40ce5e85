"""A picture of one transfer: the retrieved record beside the target, waypoints, contact, direction."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ram_drake.memory.record import AffordanceRecord
from ram_drake.perception.transfer import Affordance2D


def draw_arrow(
    draw: ImageDraw.ImageDraw,
    start: np.ndarray,
    direction: np.ndarray,
    length: float,
    colour: tuple[int, int, int],
    width: int,
) -> None:
    end = start + length * direction
    draw.line([tuple(start), tuple(end)], fill=colour, width=width)
    normal = np.array([-direction[1], direction[0]])
    head = [
        tuple(end),
        tuple(end - 0.25 * length * direction + 0.12 * length * normal),
        tuple(end - 0.25 * length * direction - 0.12 * length * normal),
    ]
    draw.polygon(head, fill=colour)


def draw_points(
    draw: ImageDraw.ImageDraw,
    points: np.ndarray,
    colour: tuple[int, int, int],
    radius: float,
    offset_u: float = 0.0,
) -> None:
    for u, v in points:
        draw.ellipse(
            [u + offset_u - radius, v - radius, u + offset_u + radius, v + radius], outline=colour, width=2
        )


def transfer_figure(
    record: AffordanceRecord, record_image: np.ndarray, target_image: np.ndarray, affordance: Affordance2D
) -> Image.Image:
    """Left: the record's image with its waypoints (contact in red). Right: the target with the
    transferred waypoints (inliers green, outliers grey), the contact c2D (red) and tau2D (arrow)."""
    height = max(record_image.shape[0], target_image.shape[0])
    width = record_image.shape[1] + target_image.shape[1]
    canvas = Image.new("RGB", (width, height), (255, 255, 255))
    canvas.paste(Image.fromarray(record_image), (0, 0))
    canvas.paste(Image.fromarray(target_image), (record_image.shape[1], 0))
    draw = ImageDraw.Draw(canvas)
    radius = max(2.0, 0.008 * height)
    source = record.waypoints
    draw_points(draw, source[1:], (255, 200, 0), radius)
    draw_points(draw, source[:1], (255, 0, 0), 1.5 * radius)
    offset = record_image.shape[1]
    waypoints = affordance.waypoints_uv
    draw_points(draw, waypoints[affordance.inliers], (0, 220, 0), radius, offset)
    draw_points(draw, waypoints[~affordance.inliers], (160, 160, 160), radius, offset)
    contact = affordance.contact_uv + [offset, 0.0]
    draw_arrow(draw, contact, affordance.direction_uv, 0.15 * height, (0, 120, 255), max(2, int(radius)))
    draw_points(draw, contact[None], (255, 0, 0), 1.5 * radius)
    return canvas
