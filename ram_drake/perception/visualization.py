"""A picture of one transfer: the retrieved record beside the target, waypoints, contact, direction."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from ram_drake.memory.record import AffordanceRecord
from ram_drake.perception.transfer import Affordance2D

TRUTH_COLOUR = (255, 0, 255)  # the true part and motion, where a panel shows them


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


def mask_outline(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the mask's pixels that have a 4-neighbour off it (its outline)."""
    mask = np.asarray(mask, dtype=bool)
    padded = np.pad(mask, 1)
    interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    return mask & ~interior


def transfer_figure(
    record: AffordanceRecord, record_image: np.ndarray, target_image: np.ndarray, affordance: Affordance2D
) -> Image.Image:
    """Left: the record's image with its waypoints (contact in red). Right: the target with the
    transferred waypoints (inliers green, outliers grey), the contact c2D (red) and tau2D (arrow)."""
    return affordance_panel(
        record_image,
        record.waypoints,
        target_image,
        affordance.waypoints_uv,
        affordance.inliers,
        affordance.contact_uv,
        affordance.direction_uv,
    )


def affordance_panel(
    record_image: np.ndarray,
    record_waypoints: np.ndarray,
    target_image: np.ndarray,
    waypoints_uv: np.ndarray,
    inliers: np.ndarray,
    contact_uv: np.ndarray,
    direction_uv: np.ndarray,
    part_mask: np.ndarray | None = None,
    true_direction_uv: np.ndarray | None = None,
    caption: str | None = None,
) -> Image.Image:
    """The record's image with its waypoints (contact red, the rest yellow) beside the target image
    with the transferred waypoints (RANSAC inliers green, outliers grey), c2D (red) and tau2D (blue
    arrow); optionally the true part's outline and true direction (magenta) and a caption below.
    All pixels (u, v) are in their own image."""
    caption_height = 14 * len(caption.splitlines()) + 6 if caption else 0
    height = max(record_image.shape[0], target_image.shape[0])
    width = record_image.shape[1] + target_image.shape[1]
    canvas = Image.new("RGB", (width, height + caption_height), (255, 255, 255))
    canvas.paste(Image.fromarray(record_image), (0, 0))
    offset = record_image.shape[1]
    target = np.array(target_image, dtype=np.uint8)
    if part_mask is not None:
        target[mask_outline(part_mask)] = TRUTH_COLOUR
    canvas.paste(Image.fromarray(target), (offset, 0))
    draw = ImageDraw.Draw(canvas)
    radius = max(2.0, 0.008 * height)
    source = np.asarray(record_waypoints, dtype=float)
    draw_points(draw, source[1:], (255, 200, 0), radius)
    draw_points(draw, source[:1], (255, 0, 0), 1.5 * radius)
    waypoints = np.asarray(waypoints_uv, dtype=float)
    inliers = np.asarray(inliers, dtype=bool)
    draw_points(draw, waypoints[inliers], (0, 220, 0), radius, offset)
    draw_points(draw, waypoints[~inliers], (160, 160, 160), radius, offset)
    contact = np.asarray(contact_uv, dtype=float) + [offset, 0.0]
    if true_direction_uv is not None:
        draw_arrow(draw, contact, np.asarray(true_direction_uv, float), 0.15 * height, TRUTH_COLOUR, 2)
    draw_arrow(
        draw, contact, np.asarray(direction_uv, float), 0.15 * height, (0, 120, 255), max(2, int(radius))
    )
    draw_points(draw, contact[None], (255, 0, 0), 1.5 * radius)
    if caption:
        draw.multiline_text((4, height + 3), caption, fill=(0, 0, 0), spacing=2)
    return canvas
