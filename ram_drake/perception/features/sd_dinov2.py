"""SD-DINOv2 (Zhang et al. 2023, "A tale of two features"): DIFT and DINOv2 features, each
L2-normalised, concatenated. The hypercolumn sampler normalises each level at every sample, so the
two levels below are exactly that concatenation. Semantic stage: see semantic_companion.
"""

from __future__ import annotations

import numpy as np

from ram_drake.perception.features.base import FeatureBackend, FeatureLevel, local_weights_id
from ram_drake.perception.features.dift import DiftBackend
from ram_drake.perception.features.dinov2 import dinov2_levels, load_dinov2
from ram_drake.perception.features.semantic_companion import DenseWithSemanticCompanion


class SdDinov2Backend(DenseWithSemanticCompanion):
    name = "sd_dinov2"

    def __init__(
        self,
        sd_model_dir: str | None = None,
        dinov2_model_dir: str | None = None,
        dinov2_model_id: str = "facebook/dinov2-base",
        dinov2_image_size: int = 448,
        semantic: FeatureBackend | None = None,
        **dift_options,
    ):
        """dift_options: DiftBackend's (image_size, timestep, up_ft_index, ensemble_size, ...)."""
        if semantic is None:
            from ram_drake.perception.features.default import DefaultBackend

            semantic = DefaultBackend()
        self.dift = DiftBackend(model_dir=sd_model_dir, semantic=semantic, **dift_options)
        self.dinov2 = load_dinov2(dinov2_model_dir or dinov2_model_id)
        self.counters.model_loads += 1
        self.dinov2_image_size = dinov2_image_size
        super().__init__(
            {
                "dift": self.dift.settings,
                "dinov2": dinov2_model_id if dinov2_model_dir is None else local_weights_id(dinov2_model_dir),
                "dinov2_image_size": dinov2_image_size,
            },
            semantic,
        )

    def components(self) -> tuple[FeatureBackend, ...]:
        return (*super().components(), self.dift)

    def dense_levels(self, image: np.ndarray) -> list[FeatureLevel]:
        return self.dift.dense_levels(image) + dinov2_levels(self.dinov2, image, self.dinov2_image_size)
