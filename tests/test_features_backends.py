"""Feature backends: the offline default one, and every neural loader on a tiny random model."""

import json

import numpy as np
import pytest
import torch

from ram_drake.perception.errors import PerceptionError, WeightsNotFoundError
from ram_drake.perception.features import make_backend, parse_backend_options
from ram_drake.perception.features.base import bilinear_norms, touched_pixels
from tests.doubles.perception import PatchBackend, default_backend, textured_image

HEIGHT, WIDTH = 120, 160
MASK = np.zeros((HEIGHT, WIDTH), dtype=bool)
MASK[30:90, 40:130] = True


@pytest.fixture(scope="session")
def default():
    return default_backend()


@pytest.fixture(scope="module")
def image():
    return textured_image(HEIGHT, WIDTH, seed=4)


def test_default_backend_runs_offline_with_the_documented_shapes(default, image):
    _, extractions = default.counters.snapshot()
    encoded = default.encode(image)
    assert default.counters.feature_extractions == extractions + 1
    shapes = {level.name: tuple(level.values.shape) for level in encoded.levels}
    # TensorFlow "SAME" padding: ceil(size / stride) at strides 8, 16, 32, 32.
    assert shapes == {
        "block4": (40, 15, 20),
        "block10": (112, 8, 10),
        "block15": (320, 4, 5),
        "head": (1280, 4, 5),
    }
    dense = encoded.dense(MASK, 32)
    assert dense.features.shape == (32, 32, 1752) and np.isfinite(dense.features).all()
    # Each level is unit-norm at every sample: the hypercolumn's norm is sqrt(4).
    np.testing.assert_allclose(np.linalg.norm(dense.features, axis=2), 2.0, rtol=1e-4)
    assert dense.cell_mask.all()  # a rectangle mask fills its own box
    assert dense.box == (39.5, 29.5, 129.5, 89.5)  # pixel edges of MASK's box
    centres = dense.cell_centers_uv()  # 90 x 60 px over 32 x 32 cells
    np.testing.assert_allclose(centres[0, 0], [39.5 + 90 / 64, 29.5 + 60 / 64])
    np.testing.assert_allclose(centres[-1, -1], [129.5 - 90 / 64, 89.5 - 60 / 64])
    embedding = default.embed_encoded(encoded, MASK)
    assert embedding.shape == (1280,) and np.isclose(np.linalg.norm(embedding), 1.0)
    text = default.text_embedding("open the drawer")
    assert text.shape == (384,) and np.isclose(np.linalg.norm(text), 1.0)
    assert -1.0 <= default.image_text_score(image, "drawer", MASK) <= 1.0
    probabilities = default.semantic_vector(encoded, MASK)
    assert probabilities.shape == (1000,) and np.isclose(probabilities.sum(), 1.0, atol=1e-5)


def test_folded_batch_norms_compute_the_same_network():
    from ram_drake.perception.features.efficientnet_lite import EfficientNetLite0

    torch.manual_seed(0)
    network = EfficientNetLite0().eval()
    for norm in (m for m in network.modules() if isinstance(m, torch.nn.BatchNorm2d)):
        norm.running_mean.uniform_(-0.5, 0.5)
        norm.running_var.uniform_(0.5, 2.0)
        norm.weight.data.uniform_(0.5, 1.5)
        norm.bias.data.uniform_(-0.2, 0.2)
    x = torch.randn(1, 3, 64, 96)
    with torch.inference_mode():
        before = network.forward_levels(x, (4, 10))
        network.fold_batch_norms()
        after = network.forward_levels(x, (4, 10))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in network.modules())
    for name, values in before.items():
        torch.testing.assert_close(after[name], values, rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="eval mode"):
        EfficientNetLite0().fold_batch_norms()


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("size", [(7, 9), (8, 10), (33, 48)])
def test_same_padding_matches_tensorflow_padding_by_a_padded_copy(channels_last, size):
    """SamePaddingConv2d pads only the odd row and column itself (pad_after) and leaves the
    symmetric part to the convolution: the same output as TensorFlow's SAME padding, i.e. the input
    padded by functional.pad (the extra pixel after) and convolved without padding."""
    from torch.nn import functional

    from ram_drake.perception.features.efficientnet_lite import SamePaddingConv2d

    torch.manual_seed(0)
    x = torch.randn(1, 6, *size)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    for kernel, stride, groups in ((3, 2, 6), (5, 2, 6), (3, 1, 1), (1, 1, 1)):
        conv = SamePaddingConv2d(6, 6, kernel, stride=stride, groups=groups, bias=False)
        pads = []
        for length in (size[1], size[0]):
            total = max((-(-length // stride) - 1) * stride + kernel - length, 0)
            pads += [total // 2, total - total // 2]
        expected = functional.conv2d(functional.pad(x, pads), conv.weight, None, stride, 0, 1, groups)
        with torch.inference_mode():
            torch.testing.assert_close(conv(x), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("mask_kind", ["box", "blob"])
def test_products_on_the_maps_pixels_equal_products_with_sampled_hypercolumns(default, image, mask_kind):
    mask = MASK.copy()
    if mask_kind == "blob":  # cells off the mask, and a box reaching the image border (clamped samples)
        v, u = np.mgrid[:HEIGHT, :WIDTH]
        mask = (u - 120) ** 2 / 40**2 + (v - 60) ** 2 / 70**2 <= 1
    dense = default.encode(image).dense(mask, 32)
    cells = dense.features.reshape(-1, 1752)[dense.cell_mask.reshape(-1)]
    queries = torch.from_numpy(np.random.default_rng(1).normal(size=(300, 1752)).astype(np.float32))
    expected = torch.from_numpy(cells) @ queries.T
    torch.testing.assert_close(dense.masked_cell_products()(queries), expected, rtol=1e-4, atol=1e-4)


def test_touched_pixels_and_both_ways_to_the_bilinear_norms():
    rng = np.random.default_rng(2)
    index = rng.integers(0, 50, size=(200, 4))
    pixels, position = touched_pixels(index, 60)
    expected_pixels, expected_position = np.unique(index, return_inverse=True)
    np.testing.assert_array_equal(pixels, expected_pixels)
    np.testing.assert_array_equal(position, expected_position.reshape(index.shape))
    weight = rng.random((200, 4)).astype(np.float32)
    for channels, touched in ((8, 50), (400, 50), (400, 12)):  # from the samples, twice; the Gram matrix
        pixels, position = touched_pixels(index % touched, 60)
        features = rng.normal(size=(len(pixels), channels)).astype(np.float32)
        samples = np.einsum("nk,nkc->nc", weight, features[position])
        np.testing.assert_allclose(
            bilinear_norms(features, position, weight), np.linalg.norm(samples, axis=1), rtol=1e-5
        )


def test_level_channels_are_the_encodings_blocks_and_not_an_extraction():
    backend = PatchBackend(patch=3)
    assert backend.level_channels() == (27,) and backend.load_counts() == (0, 0)
    assert backend.encode(np.zeros((20, 30, 3), np.uint8)).channels == sum(backend.level_channels())


def test_bfloat16_autocast_keeps_the_features(default, image):
    from ram_drake.perception.features.default import DefaultBackend

    fast = DefaultBackend(bfloat16=True, text_encoder=default.text)
    # Cache namespaces: the backend name and a hash of its settings, so bf16 and fp32 caches never mix.
    assert default.settings_key.startswith("default-") and fast.settings_key.startswith("default-")
    assert fast.settings_key != default.settings_key
    exact = default.encode(image).dense(MASK, 16).features.reshape(-1, 1752)
    approx = fast.encode(image).dense(MASK, 16).features.reshape(-1, 1752)
    cosine = np.sum(exact * approx, axis=1) / np.linalg.norm(exact, axis=1) / np.linalg.norm(approx, axis=1)
    assert approx.dtype == np.float32 and cosine.mean() > 0.99


def test_conse_score_ranks_the_predicted_class_name_first(default):
    names = default.class_names
    probabilities = np.zeros(1000, np.float32)
    probabilities[names.index("microwave")] = 0.9
    probabilities[names.index("refrigerator")] = 0.1
    scores = {text: default.score_semantic(probabilities, text) for text in ("microwave", "banana", "dog")}
    assert scores["microwave"] > 0.8 and scores["microwave"] > scores["banana"] + 0.3
    assert scores["microwave"] > scores["dog"] + 0.3
    batch = default.score_semantic_many(np.stack([probabilities, np.roll(probabilities, 7)]), "microwave")
    assert batch[0] == pytest.approx(scores["microwave"], abs=1e-6) and batch[1] < batch[0]


def test_unknown_backend_names_and_options_are_typed_errors():
    with pytest.raises(PerceptionError, match="unknown feature backend"):
        make_backend("resnet")
    with pytest.raises(
        PerceptionError,
        match=r"backend 'default' options: unknown field\(s\) \['colour'\]; the fields are .*max_side",
    ):
        make_backend("default", colour="red")
    with pytest.raises(PerceptionError, match="KEY=VALUE"):
        parse_backend_options(["model_dir"])


def test_each_backend_counts_its_own_loads_and_encodings(image):
    first, second = PatchBackend(), PatchBackend()
    first.encode(image)
    assert first.counters.snapshot() == (0, 1) and second.counters.snapshot() == (0, 0)


def test_sd_dinov2_options_are_checked_against_dift_too_before_any_model_loads(monkeypatch):
    import ram_drake.perception.features.default as default_module

    def no_companion(*args, **kwargs):
        pytest.fail("the default companion was loaded before the options were checked")

    monkeypatch.setattr(default_module, "DefaultBackend", no_companion)
    # Its **dift_options reach DiftBackend: an unknown key is named up front, with DIFT's options listed.
    with pytest.raises(
        PerceptionError,
        match=r"unknown field\(s\) \['colour'\]; the fields are .*dinov2_model_dir.*ensemble_size",
    ):
        make_backend("sd_dinov2", colour="red")


@pytest.mark.parametrize(
    ("name", "key"), [("dift", "semantic"), ("sd_dinov2", "semantic"), ("default", "text_encoder")]
)
def test_object_options_given_as_values_are_typed_errors(name, key):
    # `--backend-option semantic=clip` would hand the backend a string where an object is expected.
    with pytest.raises(PerceptionError, match=f"{key} takes a loaded model object"):
        make_backend(name, **parse_backend_options([f"{key}=clip"]))


def test_backend_options_parse_numbers_booleans_and_paths():
    options = parse_backend_options(["image_size=448", "bfloat16=true", "model_dir=/m/sd", "scale=0.5"])
    assert options == {"image_size": 448, "bfloat16": True, "model_dir": "/m/sd", "scale": 0.5}


# --- tiny random models through the real loading code --------------------------------------------

TINY_CLIP = {
    "embed_dim": 16,
    "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
    "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    import open_clip

    folder = tmp_path_factory.mktemp("clip")
    (folder / "ram-test-tiny-clip.json").write_text(json.dumps(TINY_CLIP))
    open_clip.add_model_config(folder / "ram-test-tiny-clip.json")
    torch.manual_seed(0)
    model = open_clip.create_model("ram-test-tiny-clip")
    with torch.no_grad():
        model.visual.proj.fill_(0.25)  # a recognisable value: the loaded weights must carry it
    torch.save(model.state_dict(), folder / "weights.pt")
    return folder / "weights.pt"


def test_clip_backend_loads_a_checkpoint_and_encodes(tiny_clip, image):
    from ram_drake.perception.features.clip import ClipBackend

    backend = ClipBackend("ram-test-tiny-clip", weights_path=str(tiny_clip))
    assert backend.load_counts() == (1, 0)
    assert torch.all(backend.model.visual.proj == 0.25)
    encoded = backend.encode(image)
    assert tuple(encoded.levels[0].values.shape) == (32, 4, 4)  # 32 px input, patch 8
    dense = encoded.dense(MASK, 8)
    assert dense.features.shape == (8, 8, 32) and np.isfinite(dense.features).all()
    embedding = backend.embed_encoded(encoded, MASK)
    assert embedding.shape == (16,) and np.isclose(np.linalg.norm(embedding), 1.0)
    score = backend.score_semantic(backend.semantic_vector(encoded, MASK), "drawer")
    assert score == pytest.approx(float(embedding @ backend.text_embedding("drawer")), abs=1e-6)
    assert backend.semantic_threshold == 0.1


def test_clip_releases_sharing_a_cached_checkpoint_name_get_their_own_settings_key(tiny_clip, monkeypatch):
    # Every release in the Hugging Face cache has the same checkpoint file name: the tag must count.
    import ram_drake.perception.features.clip as clip

    monkeypatch.setattr(clip, "cached_open_clip_checkpoint", lambda model_name, pretrained: str(tiny_clip))
    laion = clip.ClipBackend("ram-test-tiny-clip", "laion2b_s34b_b88k")
    openai = clip.ClipBackend("ram-test-tiny-clip", "openai")
    assert laion.settings["pretrained"] == "laion2b_s34b_b88k" and openai.settings["pretrained"] == "openai"
    assert laion.settings_key != openai.settings_key
    assert clip.ClipBackend("ram-test-tiny-clip", "openai").settings_key == openai.settings_key


def test_local_clip_checkpoints_are_identified_by_path_and_file(tiny_clip, tmp_path):
    import shutil

    from ram_drake.perception.features.clip import ClipBackend

    copy = tmp_path / "other" / tiny_clip.name  # the same file name in another directory
    copy.parent.mkdir()
    shutil.copy(tiny_clip, copy)
    first = ClipBackend("ram-test-tiny-clip", weights_path=str(tiny_clip))
    assert first.settings["weights"]["path"] == str(tiny_clip.resolve())
    assert ClipBackend("ram-test-tiny-clip", weights_path=str(copy)).settings_key != first.settings_key


def test_default_backend_with_other_weights_gets_its_own_settings_key(default, tmp_path):
    import shutil

    from ram_drake.perception.features.default import DefaultBackend, default_weights_path

    weights = tmp_path / "lite0.pth"
    shutil.copy(default_weights_path(), weights)
    custom = DefaultBackend(weights_path=str(weights), text_encoder=default.text)
    assert custom.settings_key != default.settings_key
    assert DefaultBackend(text_encoder=default.text).settings_key == default.settings_key


def test_clip_backend_without_weights_says_what_to_download(tmp_path, monkeypatch):
    import huggingface_hub.constants

    from ram_drake.perception.features.clip import ClipBackend

    # An empty Hugging Face cache, whatever this machine has downloaded.
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf" / "hub"))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hf" / "hub"))
    with pytest.raises(WeightsNotFoundError, match="huggingface-cli download laion/"):
        ClipBackend("ViT-B-16", "laion2b_s34b_b88k")
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        ClipBackend("ViT-B-16", weights_path=str(tmp_path / "missing.pt"))


@pytest.fixture(scope="module")
def tiny_dinov2(tmp_path_factory):
    from transformers import Dinov2Config, Dinov2Model

    folder = tmp_path_factory.mktemp("dinov2")
    torch.manual_seed(0)
    config = Dinov2Config(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        patch_size=14,
        image_size=56,
    )
    Dinov2Model(config).save_pretrained(folder)
    return folder


def test_dinov2_backend_loads_a_local_model_and_encodes(tiny_dinov2, image):
    from ram_drake.perception.features.dinov2 import Dinov2Backend

    backend = Dinov2Backend(model_dir=str(tiny_dinov2), image_size=112, semantic=PatchBackend())
    assert backend.load_counts() == (1, 0)  # DINOv2; the companion was given, not loaded
    encoded = backend.encode(image)
    assert tuple(encoded.levels[0].values.shape) == (32, 6, 8)  # 84x112 input, patch 14
    assert encoded.dense(MASK, 8).features.shape == (8, 8, 32)
    # The semantic stage is the companion's.
    companion = PatchBackend().global_embedding(image, MASK)
    np.testing.assert_allclose(backend.embed_encoded(encoded, MASK), companion)
    with pytest.raises(WeightsNotFoundError, match="huggingface-cli download facebook/dinov2-base"):
        Dinov2Backend(model_dir=str(tiny_dinov2 / "missing"), semantic=PatchBackend())


def test_local_model_directories_get_their_own_settings_key(tiny_dinov2, tmp_path):
    import shutil

    from ram_drake.perception.features.dinov2 import Dinov2Backend

    first = Dinov2Backend(model_dir=str(tiny_dinov2), semantic=PatchBackend())
    assert first.settings["model"]["path"] == str(tiny_dinov2.resolve())
    assert (
        Dinov2Backend(model_dir=str(tiny_dinov2), semantic=PatchBackend()).settings_key == first.settings_key
    )
    other = shutil.copytree(tiny_dinov2, tmp_path / "dinov2-other")  # e.g. another release
    assert Dinov2Backend(model_dir=str(other), semantic=PatchBackend()).settings_key != first.settings_key
    config = other / "config.json"  # the same directory with other contents
    before = Dinov2Backend(model_dir=str(other), semantic=PatchBackend()).settings_key
    config.write_text(config.read_text() + " ")
    assert Dinov2Backend(model_dir=str(other), semantic=PatchBackend()).settings_key != before


@pytest.fixture(scope="module")
def tiny_stable_diffusion(tmp_path_factory):
    from diffusers import AutoencoderKL, DDPMScheduler, UNet2DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    root = tmp_path_factory.mktemp("sd")
    torch.manual_seed(0)
    UNet2DConditionModel(
        block_out_channels=(32, 64),
        layers_per_block=1,
        sample_size=8,
        in_channels=4,
        out_channels=4,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
        cross_attention_dim=32,
        attention_head_dim=8,
    ).save_pretrained(root / "unet")
    AutoencoderKL(
        block_out_channels=[32, 64],
        in_channels=3,
        out_channels=3,
        latent_channels=4,
        down_block_types=["DownEncoderBlock2D"] * 2,
        up_block_types=["UpDecoderBlock2D"] * 2,
    ).save_pretrained(root / "vae")
    CLIPTextModel(
        CLIPTextConfig(
            vocab_size=64,
            hidden_size=32,
            intermediate_size=37,
            num_hidden_layers=1,
            num_attention_heads=4,
            max_position_embeddings=77,
            bos_token_id=0,
            eos_token_id=1,
            pad_token_id=1,
        )
    ).save_pretrained(root / "text_encoder")
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for index, letter in enumerate("abcdefghijklmnopqrstuvwxyz"):
        vocab[letter], vocab[f"{letter}</w>"] = 2 + index, 28 + index
    (root / "vocab.json").write_text(json.dumps(vocab))
    (root / "merges.txt").write_text("#version: 0.2\n")
    CLIPTokenizer(str(root / "vocab.json"), str(root / "merges.txt")).save_pretrained(root / "tokenizer")
    DDPMScheduler(num_train_timesteps=1000).save_pretrained(root / "scheduler")
    return root


def test_dift_backend_loads_a_diffusers_directory_and_encodes(tiny_stable_diffusion, image, tmp_path):
    import shutil

    from ram_drake.perception.features.dift import DiftBackend

    backend = DiftBackend(
        model_dir=str(tiny_stable_diffusion), image_size=64, ensemble_size=2, semantic=PatchBackend()
    )
    assert backend.load_counts() == (1, 0)
    assert backend.settings["t"] == 261 and backend.settings["up_ft_index"] == 1
    first, second = backend.encode(image), backend.encode(image)
    level = first.levels[0]
    assert tuple(level.values.shape) == (32, 32, 32)  # up-block 1 of the tiny UNet, at latent size
    assert level.stride_uv == (WIDTH / 32, HEIGHT / 32)
    torch.testing.assert_close(level.values, second.levels[0].values)  # seeded noise: deterministic
    assert first.dense(MASK, 8).features.shape == (8, 8, 32)
    with pytest.raises(WeightsNotFoundError, match="stable-diffusion-2-1"):
        DiftBackend(model_dir=str(tiny_stable_diffusion / "missing"), semantic=PatchBackend())
    # Another Stable Diffusion directory (e.g. SD 1.5 beside SD 2.1) never shares this cache namespace.
    other = shutil.copytree(tiny_stable_diffusion, tmp_path / "sd-other")
    copy = DiftBackend(model_dir=str(other), image_size=64, ensemble_size=2, semantic=PatchBackend())
    assert copy.settings_key != backend.settings_key


def test_sd_dinov2_concatenates_unit_dift_and_dinov2_features(
    tiny_stable_diffusion, tiny_dinov2, image, tmp_path
):
    import shutil

    from ram_drake.perception.features.sd_dinov2 import SdDinov2Backend

    backend = SdDinov2Backend(
        sd_model_dir=str(tiny_stable_diffusion),
        dinov2_model_dir=str(tiny_dinov2),
        dinov2_image_size=112,
        semantic=PatchBackend(),
        image_size=64,
        ensemble_size=1,
    )
    assert backend.load_counts() == (2, 0)  # Stable Diffusion (in its DIFT part) and DINOv2, once each
    dense = backend.dense_features(image, MASK, 8)
    assert dense.features.shape == (8, 8, 64)
    assert backend.load_counts() == (2, 1)  # one encode() runs every network
    np.testing.assert_allclose(np.linalg.norm(dense.features[..., :32], axis=2), 1.0, rtol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(dense.features[..., 32:], axis=2), 1.0, rtol=1e-4)
    other = shutil.copytree(tiny_dinov2, tmp_path / "dinov2-other")
    copy = SdDinov2Backend(
        sd_model_dir=str(tiny_stable_diffusion),
        dinov2_model_dir=str(other),
        dinov2_image_size=112,
        semantic=PatchBackend(),
        image_size=64,
        ensemble_size=1,
    )
    assert copy.settings_key != backend.settings_key


def test_the_text_encoder_loads_offline_without_touching_the_environment(monkeypatch):
    import os

    from ram_drake.perception.features.text import MiniLMTextEncoder

    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    encoder = MiniLMTextEncoder()  # local files only: no download is tried either way
    assert "HF_HUB_OFFLINE" not in os.environ
    assert encoder.embed(["open the drawer"]).shape == (1, 384)


def test_loading_the_text_encoder_draws_no_progress_bar_and_leaves_the_setting_as_it_was(capfd):
    from transformers.utils import logging as transformers_logging

    from ram_drake.perception.features.text import MiniLMTextEncoder

    assert transformers_logging.is_progress_bar_enabled()
    MiniLMTextEncoder()
    assert "Loading weights" not in capfd.readouterr().err
    assert transformers_logging.is_progress_bar_enabled()
