"""Backends with dense features only (DIFT, DINOv2) borrow the semantic stage from a companion.

RAM uses CLIP for semantic filtering whatever backend does geometric retrieval and transfer; here the
companion is the offline default backend unless another one (e.g. a ClipBackend) is given. One
encode() runs both networks on the image and counts as one feature extraction.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np

from ram_drake.perception.features.base import EncodedImage, FeatureBackend, FeatureLevel


class DenseWithSemanticCompanion(FeatureBackend):
    """Dense levels from this backend's network; embeddings, text and scores from `semantic`."""

    def __init__(self, settings: dict[str, Any], semantic: FeatureBackend | None):
        if semantic is None:
            from ram_drake.perception.features.default import DefaultBackend

            semantic = DefaultBackend()
        self.semantic = semantic
        self.semantic_threshold = semantic.semantic_threshold
        self.dedup_similarity = semantic.dedup_similarity
        super().__init__({**settings, "semantic": semantic.settings_key})

    def components(self) -> tuple[FeatureBackend, ...]:
        return (self.semantic,)

    @abstractmethod
    def dense_levels(self, image: np.ndarray) -> list[FeatureLevel]:
        """This backend's feature maps of an (H, W, 3) uint8 image."""

    def _encode(self, image: np.ndarray) -> EncodedImage:
        semantic = self.semantic._encode(image)
        return EncodedImage(self.dense_levels(image), image.shape[:2], {"semantic": semantic})

    def embed_encoded(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        return self.semantic.embed_encoded(encoded.extras["semantic"], mask)

    def text_embedding(self, text: str) -> np.ndarray:
        return self.semantic.text_embedding(text)

    def semantic_vector(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        return self.semantic.semantic_vector(encoded.extras["semantic"], mask)

    def score_semantic(self, semantic: np.ndarray, text: str) -> float:
        return self.semantic.score_semantic(semantic, text)

    def score_semantic_many(self, semantic: np.ndarray, text: str) -> np.ndarray:
        return self.semantic.score_semantic_many(semantic, text)

    def semantic_keys(self, semantic: np.ndarray) -> np.ndarray:
        return self.semantic.semantic_keys(semantic)

    def score_semantic_keys(self, keys: np.ndarray, text: str) -> np.ndarray:
        return self.semantic.score_semantic_keys(keys, text)


def resized_input_size(height: int, width: int, long_side: int, multiple: int) -> tuple[int, int]:
    """(h, w) with the longer side about long_side, both multiples of `multiple`, aspect kept."""
    scale = long_side / max(height, width)
    return (
        max(multiple, round(height * scale / multiple) * multiple),
        max(multiple, round(width * scale / multiple) * multiple),
    )
