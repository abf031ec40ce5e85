"""CLIP (open_clip) as a backend: ViT patch tokens as dense features, the joint embedding space for the
image embedding, text embedding and image-text score (the RAM authors' semantic filter).

- Dense features: the last transformer block's patch tokens (forward_intermediates), on the image
  resized to the model's square input (stride = patch size of the resized image, per axis).
- Global embedding / semantic vector: encode_image of the crop around the object mask (the tower runs a
  second time on the crop, as RAM retrieves on object-centric images), unit norm.
- Image-text score: cosine of that embedding and encode_text(object name); threshold 0.1 (authors).
Weights: a local checkpoint file (weights_path) or the Hugging Face cache of the open_clip release
(local files only: nothing is downloaded).
"""

from __future__ import annotations

import pickle

import numpy as np
import torch
from torch.nn import functional

from ram_drake.perception.errors import WeightsFileError, WeightsNotFoundError
from ram_drake.perception.features.base import (
    EncodedImage,
    FeatureBackend,
    FeatureLevel,
    brief_error,
    check_checkpoint_file,
    check_mask,
    local_weights_id,
    mask_box,
)

CHECKPOINT_NAMES = ("open_clip_model.safetensors", "open_clip_pytorch_model.bin")


def cached_open_clip_checkpoint(model_name: str, pretrained: str) -> str | None:
    """The checkpoint of an open_clip release in the local Hugging Face cache, if it is there."""
    import open_clip
    from huggingface_hub import try_to_load_from_cache

    config = open_clip.get_pretrained_cfg(model_name, pretrained) or {}
    repo = config.get("hf_hub", "").rstrip("/")
    for filename in CHECKPOINT_NAMES if repo else ():
        path = try_to_load_from_cache(repo, filename)
        if isinstance(path, str):
            return path
    return None


class ClipBackend(FeatureBackend):
    name = "clip"
    semantic_threshold = 0.1

    def __init__(
        self,
        model_name: str = "ViT-B-16",
        pretrained: str = "laion2b_s34b_b88k",
        weights_path: str | None = None,
    ):
        if weights_path is not None:  # before open_clip (seconds to import) and the model are loaded
            check_checkpoint_file(weights_path, "open_clip weights_path")
        import open_clip

        from_cache = weights_path is None
        if from_cache:
            weights_path = cached_open_clip_checkpoint(model_name, pretrained)
            if weights_path is None:
                repo = (open_clip.get_pretrained_cfg(model_name, pretrained) or {}).get("hf_hub", "?")
                raise WeightsNotFoundError(
                    f"open_clip weights for {model_name}/{pretrained} are not on this machine: download "
                    f"them once (`huggingface-cli download {repo.rstrip('/')}`, into the Hugging Face "
                    f"cache) or pass weights_path=FILE (an open_clip checkpoint)"
                )
        # The cache namespace names the release (pretrained) and, for a local checkpoint, the file itself:
        # every cached release's checkpoint has the same generic file name.
        weights = {} if from_cache else {"weights": local_weights_id(weights_path)}
        try:
            self.model = open_clip.create_model(model_name, pretrained=str(weights_path)).eval()
        except (RuntimeError, ValueError, KeyError, IndexError, EOFError, pickle.UnpicklingError) as error:
            # A damaged file (the unpickler's KeyError/IndexError/EOFError) or another model's parameters.
            raise WeightsFileError(
                f"{weights_path} is not an open_clip {model_name} checkpoint ({brief_error(error)})"
            ) from None
        self.counters.model_loads += 1
        self.tokenizer = open_clip.get_tokenizer(model_name)
        self.image_size = self.model.visual.image_size
        if isinstance(self.image_size, int):
            self.image_size = (self.image_size, self.image_size)
        self.mean = torch.tensor(open_clip.OPENAI_DATASET_MEAN)[:, None, None]
        self.std = torch.tensor(open_clip.OPENAI_DATASET_STD)[:, None, None]
        self._text_cache: dict[str, np.ndarray] = {}
        super().__init__(
            {
                "model": model_name,
                "pretrained": pretrained,
                **weights,
                "image_size": list(self.image_size),
            }
        )

    def _input(self, image: np.ndarray) -> torch.Tensor:
        x = torch.tensor(image).permute(2, 0, 1)[None].float() / 255.0
        x = functional.interpolate(x, size=tuple(self.image_size), mode="bicubic", align_corners=False)
        return (x.clamp(0, 1) - self.mean) / self.std

    def _encode(self, image: np.ndarray) -> EncodedImage:
        height, width = image.shape[:2]
        out = self.model.visual.forward_intermediates(
            self._input(image), indices=1, intermediates_only=True, output_fmt="NCHW"
        )
        values = out["image_intermediates"][-1][0].contiguous()  # (C, h, w)
        rows, cols = values.shape[1:]
        level = FeatureLevel("clip", values, width / cols, (width / cols, height / rows))
        return EncodedImage([level], (height, width), {"image": image})

    @torch.inference_mode()
    def embed_encoded(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        image = encoded.extras["image"]
        mask = check_mask(mask, image.shape)
        u_min, v_min, u_max, v_max = mask_box(mask)
        crop = image[int(v_min + 0.5) : int(v_max + 0.5), int(u_min + 0.5) : int(u_max + 0.5)]
        embedding = self.model.encode_image(self._input(np.ascontiguousarray(crop)))[0]
        return functional.normalize(embedding, dim=0).numpy()

    @torch.inference_mode()
    def text_embedding(self, text: str) -> np.ndarray:
        if text not in self._text_cache:
            embedding = self.model.encode_text(self.tokenizer([text]))[0]
            self._text_cache[text] = functional.normalize(embedding, dim=0).numpy()
        return self._text_cache[text]

    def semantic_vector(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        return self.embed_encoded(encoded, mask)

    def score_semantic(self, semantic: np.ndarray, text: str) -> float:
        return float(np.asarray(semantic) @ self.text_embedding(text))

    def score_semantic_many(self, semantic: np.ndarray, text: str) -> np.ndarray:
        return np.asarray(semantic, dtype=np.float32) @ self.text_embedding(text)
