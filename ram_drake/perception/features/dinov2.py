"""DINOv2 (Oquab et al. 2023) patch features via transformers' Dinov2Model, from local weights only.

Dense features: the last layer's patch tokens (stride = patch size, 14 px of the resized input).
The image is resized so its longer side is image_size (a multiple of the patch size), aspect kept;
Dinov2Model interpolates its position embeddings to that grid. Semantic stage: see
semantic_companion. Weights: a local directory saved with save_pretrained, or the Hugging Face cache
of model_id (local_files_only: nothing is downloaded).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional

from ram_drake.perception.errors import WeightsNotFoundError
from ram_drake.perception.features.base import (
    FeatureBackend,
    FeatureLevel,
    local_weights_id,
    quiet_weight_loading,
)
from ram_drake.perception.features.semantic_companion import DenseWithSemanticCompanion, resized_input_size

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def load_dinov2(source: str):
    from transformers import Dinov2Model

    try:
        with quiet_weight_loading():
            model = Dinov2Model.from_pretrained(source, local_files_only=True)
    except OSError as error:
        raise WeightsNotFoundError(
            f"DINOv2 weights not found at {source!r} (local files only). Download them once, e.g. "
            f"`huggingface-cli download facebook/dinov2-base` (into the Hugging Face cache), or save a "
            f"model with save_pretrained into a directory and pass model_dir=DIR ({error})"
        ) from None
    return model.eval()


def dinov2_levels(model, image: np.ndarray, image_size: int, name: str = "dinov2") -> list[FeatureLevel]:
    """The last layer's patch tokens of an (H, W, 3) uint8 image as one (C, h, w) level."""
    height, width = image.shape[:2]
    patch = model.config.patch_size
    size = resized_input_size(height, width, image_size, patch)
    x = torch.tensor(image).permute(2, 0, 1)[None].float() / 255.0
    x = functional.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    x = (x - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[:, None, None]
    tokens = model(pixel_values=x).last_hidden_state[0, 1:]  # drop the CLS token
    rows, cols = size[0] // patch, size[1] // patch
    tokens = tokens[-rows * cols :]  # register tokens, if any, come before the patches
    values = tokens.T.reshape(-1, rows, cols).contiguous()
    return [FeatureLevel(name, values, float(patch), (width / cols, height / rows))]


class Dinov2Backend(DenseWithSemanticCompanion):
    """DINOv2 dense features; semantic filtering by the companion backend (default: offline)."""

    name = "dinov2"

    def __init__(
        self,
        model_dir: str | None = None,
        model_id: str = "facebook/dinov2-base",
        image_size: int = 448,
        semantic: FeatureBackend | None = None,
    ):
        source = model_dir or model_id
        self.model = load_dinov2(source)
        self.counters.model_loads += 1
        self.image_size = image_size
        super().__init__(
            {
                "model": model_id if model_dir is None else local_weights_id(model_dir),
                "image_size": image_size,
                "hidden_size": self.model.config.hidden_size,
            },
            semantic,
        )

    def dense_levels(self, image: np.ndarray) -> list[FeatureLevel]:
        return dinov2_levels(self.model, image, self.image_size)
