"""Test doubles and synthetic images shared by the perception tests.

PatchBackend is a fast, deterministic backend: 5x5 raw-pixel patches as dense features (exactly
translation-equivariant at integer shifts), colour histograms as image embeddings, hashed character
trigrams as text embeddings and a constant image-text score.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np
import torch
from PIL import Image, ImageDraw
from torch.nn import functional

from ram_drake.perception.features.base import EncodedImage, FeatureBackend, FeatureLevel, check_mask


class PatchBackend(FeatureBackend):
    name = "patch"

    def __init__(self, patch: int = 5):
        super().__init__({"patch": patch})
        self.patch = patch

    def _encode(self, image: np.ndarray) -> EncodedImage:
        x = torch.tensor(image).permute(2, 0, 1)[None].float() / 255.0
        patches = functional.unfold(functional.pad(x, [self.patch // 2] * 4, mode="replicate"), self.patch)
        values = patches.reshape(-1, image.shape[0], image.shape[1]) - 0.5
        return EncodedImage([FeatureLevel("patch", values, 1.0)], image.shape[:2])

    def embed_encoded(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        mask = check_mask(mask, encoded.image_shape)
        level = encoded.levels[0].values
        centre = (self.patch * self.patch) // 2
        rgb = level[[centre, centre + self.patch**2, centre + 2 * self.patch**2]] + 0.5  # (3, H, W)
        pixels = rgb[:, torch.from_numpy(mask)].T.numpy()
        histogram, _ = np.histogramdd(pixels, bins=4, range=[(0, 1)] * 3)
        vector = histogram.reshape(-1).astype(np.float32)
        return vector / np.linalg.norm(vector)

    def text_embedding(self, text: str) -> np.ndarray:
        vector = np.zeros(256, np.float32)
        padded = f"  {text.lower()}  "
        for i in range(len(padded) - 2):
            vector[int(hashlib.md5(padded[i : i + 3].encode()).hexdigest(), 16) % 256] += 1.0
        return vector / np.linalg.norm(vector)

    def semantic_vector(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        return np.ones(1, np.float32)

    def score_semantic(self, semantic: np.ndarray, text: str) -> float:
        return 1.0


def textured_image(height: int, width: int, seed: int, shapes: int = 200) -> np.ndarray:
    """(H, W, 3) uint8: random coloured ellipses and rectangles on grey plus pixel noise."""
    rng = np.random.default_rng(seed)
    image = Image.new("RGB", (width, height), (120, 110, 100))
    draw = ImageDraw.Draw(image)
    for _ in range(shapes):
        x, y, size = rng.integers(0, width), rng.integers(0, height), rng.integers(4, 18)
        colour = tuple(int(c) for c in rng.integers(0, 255, 3))
        if rng.random() < 0.5:
            draw.ellipse([x, y, x + size, y + size], fill=colour)
        else:
            draw.rectangle([x, y, x + size, y + 0.6 * size], fill=colour)
    noise = rng.integers(-25, 26, (height, width, 3))  # pixel-level texture inside flat shapes
    return np.clip(np.asarray(image).astype(int) + noise, 0, 255).astype(np.uint8)


@lru_cache(maxsize=1)
def default_backend():
    """The default backend, loaded once per test session (it takes seconds)."""
    from ram_drake.perception.features.default import DefaultBackend

    return DefaultBackend()
