"""DIFT (Tang et al. 2023, "Emergent correspondence from image diffusion") on Stable Diffusion 2.1.

The image (resized to image_size x image_size, scaled to [-1, 1]) is VAE-encoded, noised to timestep t
(261), and the UNet's up-block `up_ft_index` (1) output is taken, averaged over an ensemble of noise
draws (DIFT: 8 at 768 px; the RAM authors used 448 px and 2): one (C, h, w) level, unnormalised as the
authors use it (the hypercolumn sampler L2-normalises it). The UNet stops right after that block.
Semantic stage: see semantic_companion. Weights: a diffusers model directory (unet/, vae/,
text_encoder/, tokenizer/, scheduler/) or the Hugging Face cache of model_id, local files only.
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
from ram_drake.perception.features.semantic_companion import DenseWithSemanticCompanion


class _UpBlockReachedError(Exception):
    """Raised by the forward hook to stop the UNet once the wanted up-block has run."""


def load_stable_diffusion_parts(source: str) -> dict:
    """unet, vae, text_encoder, tokenizer and scheduler of a diffusers model, from local files only."""
    from diffusers import AutoencoderKL, DDPMScheduler, UNet2DConditionModel
    from transformers import CLIPTextModel, CLIPTokenizer

    loaders = {
        "unet": UNet2DConditionModel,
        "vae": AutoencoderKL,
        "text_encoder": CLIPTextModel,
        "tokenizer": CLIPTokenizer,
        "scheduler": DDPMScheduler,
    }
    parts = {}
    for subfolder, loader in loaders.items():
        try:
            with quiet_weight_loading():
                parts[subfolder] = loader.from_pretrained(source, subfolder=subfolder, local_files_only=True)
        except (OSError, ValueError) as error:
            raise WeightsNotFoundError(
                f"Stable Diffusion part {subfolder!r} not found at {source!r} (local files only). Download "
                f"the model once (`huggingface-cli download stabilityai/stable-diffusion-2-1`, into the "
                f"Hugging Face cache) or pass model_dir=DIR, a diffusers directory with unet/, vae/, "
                f"text_encoder/, tokenizer/ and scheduler/ ({type(error).__name__}: {error})"
            ) from None
    for name in ("unet", "vae", "text_encoder"):
        parts[name].eval()
    return parts


class DiftBackend(DenseWithSemanticCompanion):
    """Diffusion features; semantic filtering by the companion backend (default: offline)."""

    name = "dift"

    def __init__(
        self,
        model_dir: str | None = None,
        model_id: str = "stabilityai/stable-diffusion-2-1",
        image_size: int = 768,
        timestep: int = 261,
        up_ft_index: int = 1,
        ensemble_size: int = 8,
        prompt: str = "",
        seed: int = 0,
        semantic: FeatureBackend | None = None,
    ):
        parts = load_stable_diffusion_parts(model_dir or model_id)
        self.counters.model_loads += 1
        self.unet, self.vae, self.scheduler = parts["unet"], parts["vae"], parts["scheduler"]
        if not 0 <= up_ft_index < len(self.unet.up_blocks):
            raise ValueError(f"up_ft_index must be in [0, {len(self.unet.up_blocks)}), got {up_ft_index}")
        tokenizer, text_encoder = parts["tokenizer"], parts["text_encoder"]
        with torch.inference_mode():
            length = min(tokenizer.model_max_length, text_encoder.config.max_position_embeddings)
            tokens = tokenizer(
                [prompt], padding="max_length", max_length=length, truncation=True, return_tensors="pt"
            )
            self.prompt_embedding = text_encoder(tokens.input_ids)[0]  # (1, L, D), computed once
        self.image_size, self.timestep, self.up_ft_index = image_size, timestep, up_ft_index
        self.ensemble_size, self.seed = ensemble_size, seed
        super().__init__(
            {
                "model": model_id if model_dir is None else local_weights_id(model_dir),
                "image_size": image_size,
                "t": timestep,
                "up_ft_index": up_ft_index,
                "ensemble": ensemble_size,
                "prompt": prompt,
                "seed": seed,
            },
            semantic,
        )

    def dense_levels(self, image: np.ndarray) -> list[FeatureLevel]:
        height, width = image.shape[:2]
        x = torch.tensor(image).permute(2, 0, 1)[None].float() / 127.5 - 1.0
        x = functional.interpolate(
            x, size=(self.image_size, self.image_size), mode="bilinear", antialias=True, align_corners=False
        )
        latents = self.vae.encode(x).latent_dist.mode() * self.vae.config.scaling_factor
        latents = latents.expand(self.ensemble_size, -1, -1, -1)
        generator = torch.Generator().manual_seed(self.seed)  # the same noise for every image
        noise = torch.randn(latents.shape, generator=generator)
        t = torch.tensor([self.timestep])
        noisy = self.scheduler.add_noise(latents, noise, t)
        captured = {}

        def capture(module, inputs, output):
            captured["features"] = output
            raise _UpBlockReachedError

        hook = self.unet.up_blocks[self.up_ft_index].register_forward_hook(capture)
        try:
            prompt = self.prompt_embedding.expand(self.ensemble_size, -1, -1)
            self.unet(noisy, t, encoder_hidden_states=prompt)
        except _UpBlockReachedError:
            pass
        finally:
            hook.remove()
        values = captured["features"].mean(dim=0).contiguous()  # (C, h, w)
        rows, cols = values.shape[1:]
        return [FeatureLevel("dift", values, width / cols, (width / cols, height / rows))]
