"""A contact sheet of memory records: each image with its object mask, waypoints and contact drawn."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ram_drake.memory.record import AffordanceRecord
from ram_drake.memory.store import MemoryStore

_CAPTION_HEIGHT = 30
TRAJECTORY_COLOUR = (255, 220, 0)
CONTACT_COLOUR = (255, 40, 40)
_BACKGROUND = (32, 32, 32)


def draw_record(image: np.ndarray, mask: np.ndarray, waypoints: np.ndarray, width: int) -> Image.Image:
    """One tile `width` pixels wide: the image, dimmed off the object mask, with the waypoints (yellow
    polyline, from the contact) and the contact (red ring); waypoints are (u, v) pixels of `image`."""
    dimmed = np.where(mask[:, :, None], image, (image * 0.35).astype(np.uint8))
    scale = width / image.shape[1]
    tile = Image.fromarray(dimmed).resize((width, max(1, round(image.shape[0] * scale))), Image.BILINEAR)
    draw = ImageDraw.Draw(tile)
    # Pixel centres: (u, v) maps to ((u + 0.5) * scale, (v + 0.5) * scale) in the tile.
    points = [((u + 0.5) * scale, (v + 0.5) * scale) for u, v in np.asarray(waypoints, float)]
    draw.line(points, fill=TRAJECTORY_COLOUR, width=2)
    for x, y in points[1:]:
        draw.ellipse((x - 1.5, y - 1.5, x + 1.5, y + 1.5), fill=TRAJECTORY_COLOUR)
    x, y = points[0]
    draw.ellipse((x - 5, y - 5, x + 5, y + 5), outline=CONTACT_COLOUR, width=2)
    return tile


def draw_contact_sheet(
    store: MemoryStore, records: Sequence[AffordanceRecord], columns: int = 4, tile_width: int = 240
) -> Image.Image:
    """All `records` in a grid, each captioned with its id, source and task."""
    if not records:
        raise ValueError("no records to draw: the contact sheet needs at least one")
    tiles = [draw_record(store.load_image(r), store.load_mask(r), r.waypoints, tile_width) for r in records]
    cell_height = max(tile.height for tile in tiles) + _CAPTION_HEIGHT
    columns = min(columns, len(tiles))
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * tile_width, rows * cell_height), _BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    for index, (record, tile) in enumerate(zip(records, tiles, strict=True)):
        x, y = (index % columns) * tile_width, (index // columns) * cell_height
        sheet.paste(tile, (x, y))
        caption = f"{record.record_id} [{record.source}]\n{record.task}"
        draw.multiline_text((x + 4, y + tile.height + 2), caption, fill=(230, 230, 230), font=font)
    return sheet
