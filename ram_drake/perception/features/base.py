"""The feature-backend interface: dense per-pixel features, image and text embeddings, image-text score.

Pixels are (u, v): u to the right (column), v down (row), with the centre of the top-left pixel at
(0, 0). Dense features are never built at full resolution: a backend encodes an image once into a few
feature maps (levels, each with a stride in pixels) and samples them, bilinearly, at the cell centres
of a regular grid laid over the box that holds the object's mask (DenseFeatures).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional

from ram_drake.perception.errors import PerceptionError, WeightsFileError, WeightsNotFoundError


@contextmanager
def quiet_weight_loading() -> Iterator[None]:
    """transformers' "Loading weights" progress bar off while a model loads (a bar per load on the
    user's stderr, for a few ms of work), as it was again afterwards."""
    from transformers.utils import logging as transformers_logging

    enabled = transformers_logging.is_progress_bar_enabled()
    transformers_logging.disable_progress_bar()
    try:
        yield
    finally:
        if enabled:
            transformers_logging.enable_progress_bar()


class LoadCounter:
    """One backend's model loads and image encodings (feature extractions), for `ram-drake perf` and
    tests: each FeatureBackend has its own (FeatureBackend.counters), no process-wide state."""

    def __init__(self) -> None:
        self.model_loads = 0
        self.feature_extractions = 0

    def snapshot(self) -> tuple[int, int]:
        return self.model_loads, self.feature_extractions


def check_image(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB, or a PerceptionError naming the shape or dtype found."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise PerceptionError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise PerceptionError(f"image must be uint8 RGB (0-255), got {image.dtype}; convert it first")
    return image


def check_mask(mask: np.ndarray | None, image_shape: tuple[int, ...]) -> np.ndarray:
    """A (H, W) bool object mask (the whole image when mask is None); empty -> PerceptionError."""
    height, width = image_shape[:2]
    if mask is None:
        return np.ones((height, width), dtype=bool)
    mask = np.asarray(mask)
    if mask.shape != (height, width):
        raise PerceptionError(f"mask is {mask.shape} but the image is {(height, width)}; they must match")
    mask = mask.astype(bool)
    if not mask.any():
        raise PerceptionError("object mask is empty (no pixel set): segment the object or pass no mask")
    return mask


def mask_box(mask: np.ndarray, margin: float = 0.0) -> tuple[float, float, float, float]:
    """(u_min, v_min, u_max, v_max): pixel-edge box around the mask, grown by margin x its size."""
    v, u = np.nonzero(mask)
    u_min, u_max = u.min() - 0.5, u.max() + 0.5
    v_min, v_max = v.min() - 0.5, v.max() + 0.5
    du, dv = margin * (u_max - u_min), margin * (v_max - v_min)
    height, width = mask.shape
    return (
        max(u_min - du, -0.5),
        max(v_min - dv, -0.5),
        min(u_max + du, width - 0.5),
        min(v_max + dv, height - 0.5),
    )


class DenseFeatures:
    """Features at the cell centres of a grid over a pixel box.

    features: (Hg, Wg, C) float32, sampled from the encoder's levels when first read (geometric
    retrieval needs only products with them: masked_cell_products); cell (row i, column j) has its
    centre at pixel u = u_min + (j + 0.5) (u_max - u_min) / Wg, v = v_min + (i + 0.5) (v_max - v_min) / Hg.
    cell_mask: (Hg, Wg) bool, whether each cell centre lies on the object mask.
    """

    def __init__(
        self,
        box: tuple[float, float, float, float],
        cell_mask: np.ndarray,
        levels: tuple[FeatureLevel, ...],
    ):
        self.box = box
        self.cell_mask = cell_mask
        self.levels = levels  # the encoder maps the features are sampled from
        self._features: np.ndarray | None = None

    @property
    def features(self) -> np.ndarray:
        if self._features is None:
            centers = self.cell_centers_uv()
            self._features = hypercolumns(self.levels, centers.reshape(-1, 2)).reshape(*centers.shape[:2], -1)
        return self._features

    def cell_centers_uv(self) -> np.ndarray:
        """(Hg, Wg, 2) pixel (u, v) of every cell centre."""
        return grid_points(self.box, self.cell_mask.shape)

    def masked_cell_products(self) -> HypercolumnProducts:
        """Products of query hypercolumns with the features of the cells on the mask, row-major."""
        return HypercolumnProducts(self.levels, self.cell_centers_uv()[self.cell_mask])


def hypercolumns(levels: Sequence[FeatureLevel], uv: np.ndarray) -> np.ndarray:
    """(N, C) float32 hypercolumns at pixels uv (N, 2): each level's bilinear sample, L2-normalised,
    concatenated."""
    return torch.cat([functional.normalize(level.sample(uv), dim=1) for level in levels], dim=1).numpy()


def grid_points(box: tuple[float, float, float, float], grid_shape: tuple[int, int]) -> np.ndarray:
    """(rows, cols, 2) pixel (u, v) of the cell centres of a rows x cols grid over box."""
    rows, cols = grid_shape
    u_min, v_min, u_max, v_max = box
    u = u_min + (np.arange(cols) + 0.5) * (u_max - u_min) / cols
    v = v_min + (np.arange(rows) + 0.5) * (v_max - v_min) / rows
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


@dataclass
class FeatureLevel:
    """One encoder output: a (C, h, w) map whose pixel (x, y) covers image pixels [x s, (x + 1) s)."""

    name: str
    values: torch.Tensor  # (C, h, w) float32
    stride: float  # image pixels per map pixel (may differ per axis for resized inputs: use stride_uv)
    stride_uv: tuple[float, float] | None = None

    def sample(self, uv: np.ndarray) -> torch.Tensor:
        """Bilinear samples (N, C) at image pixels uv (N, 2); borders clamp."""
        su, sv = self.stride_uv or (self.stride, self.stride)
        _, h, w = self.values.shape
        uv_t = torch.as_tensor(np.asarray(uv, dtype=np.float32))
        x = (uv_t[:, 0] + 0.5) / su - 0.5  # map-pixel coordinates, centre of map pixel 0 at 0
        y = (uv_t[:, 1] + 0.5) / sv - 0.5
        gx = 2.0 * (x + 0.5) / w - 1.0  # align_corners=False convention
        gy = 2.0 * (y + 0.5) / h - 1.0
        grid = torch.stack([gx, gy], dim=-1)[None, None]  # (1, 1, N, 2)
        out = functional.grid_sample(
            self.values[None], grid, mode="bilinear", padding_mode="border", align_corners=False
        )
        return out[0, :, 0, :].T.contiguous()  # (N, C), rows contiguous for the per-row norms after

    def bilinear_corners(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The map pixels sample(uv) combines: flat indices y w + x (N, 4) and weights (N, 4)."""
        su, sv = self.stride_uv or (self.stride, self.stride)
        _, h, w = self.values.shape
        uv = np.asarray(uv, dtype=np.float32)
        # grid_sample's border padding clamps the map-pixel coordinates before interpolating.
        xy = (uv + np.float32(0.5)) / np.array([su, sv], dtype=np.float32) - np.float32(0.5)
        np.clip(xy, 0, np.array([w - 1, h - 1], dtype=np.float32), out=xy)
        low = np.floor(xy)
        fraction = xy - low
        low = low.astype(np.int64)
        high = np.minimum(low + 1, [w - 1, h - 1])
        (x0, y0), (x1, y1), (wx, wy) = low.T, high.T, fraction.T
        index = np.stack([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1], axis=1)
        weight = np.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy], axis=1)
        return index, weight


def sparse_rows(columns: torch.Tensor, weights: torch.Tensor, width: int) -> torch.Tensor:
    """The (N, width) sparse CSR matrix whose row i holds weights[i] (N, K) at columns[i] (N, K),
    for products with dense matrices (a column repeated in a row adds up there). Built as it is
    laid out, K entries a row: coalescing a COO matrix first sorted what is already in row order
    (0.4-1.2 ms of a 1-2 ms product)."""
    count, per_row = columns.shape
    with warnings.catch_warnings():  # torch calls its CSR layout beta; products with it are what we use
        warnings.filterwarnings("ignore", "Sparse CSR tensor support is in beta", UserWarning)
        return torch.sparse_csr_tensor(
            torch.arange(0, count * per_row + 1, per_row),
            columns.reshape(-1),
            weights.reshape(-1),
            (count, width),
            check_invariants=False,
        )


def touched_pixels(index: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(index, return_inverse=True) for indices in [0, size): the sorted distinct
    indices and each entry's position among them, by marking instead of sorting."""
    touched = np.zeros(size, dtype=bool)
    touched[index] = True
    pixels = np.flatnonzero(touched)
    position = np.cumsum(touched) - 1
    return pixels, position[index]


def bilinear_norms(features: np.ndarray, corner: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(N,) norms of the bilinear samples sum_k weight[i, k] features[corner[i, k]] (features (n, C),
    corner and weight (N, K)). From the pixels' Gram matrix (|sum_k w_k f_k|^2 = sum_kl w_k w_l
    f_k.f_l) where that is fewer multiply-adds (n^2 C < N K C: few pixels, e.g. a stride-32 level
    under a 32x32 grid), else from the samples (a sparse product)."""
    if len(features) ** 2 > corner.size:
        rows = sparse_rows(torch.from_numpy(corner), torch.from_numpy(weight), len(features))
        return (rows @ torch.from_numpy(features)).norm(dim=1).numpy()
    gram = features @ features.T  # (n, n)
    pairs = gram[corner[:, :, None], corner[:, None, :]]  # (N, K, K)
    squared = np.einsum("nk,nkl,nl->n", weight, pairs, weight)
    return np.sqrt(np.maximum(squared, 0.0))


class HypercolumnProducts:
    """Dot products of an image's hypercolumns at N fixed pixels with query hypercolumns (P, C),
    computed on each level's own map pixels.

    Per level l, the hypercolumn at pixel p is the bilinear sample F_l(p) = sum_k w_k F_l[p_k] of 4
    map pixels over its norm, so q . h(p) = sum_l sum_k (w_k / |F_l(p)|) (q_l . F_l[p_k]): the
    queries meet only the map pixels the N pixels touch (for a 32 x 32 grid over an object, about a
    tenth of the multiply-adds of products with the N hypercolumns), then a sparse matrix of the
    weights over the norms spreads those products to the pixels. The same products as
    EncodedImage.sample's hypercolumns give, up to float rounding.
    """

    def __init__(self, levels: tuple[FeatureLevel, ...], uv: np.ndarray):
        self.channels = [level.values.shape[0] for level in levels]
        self.pixel_features = []
        squared_norms = np.zeros(len(uv), np.float32)  # (N,) of the hypercolumns: 1 per level but a zero one
        spread_columns, spread_weights = [], []
        offset = 0
        corners = {}  # levels of one map size and stride (default backend: the last two) share them
        for level in levels:
            channels, height, width = level.values.shape
            geometry = (height, width, level.stride, level.stride_uv)
            if geometry not in corners:
                index, weight = level.bilinear_corners(uv)
                corners[geometry] = (weight, *touched_pixels(index, height * width))
            weight, pixels, corner = corners[geometry]
            features = level.values.reshape(channels, -1).T.numpy()[pixels]  # (n, C_l)
            length = bilinear_norms(features, corner, weight)  # |level.sample(uv)|
            norm = np.maximum(length, np.float32(1e-12))  # functional.normalize's eps
            squared_norms += (length / norm) ** 2
            self.pixel_features.append(torch.from_numpy(features))
            spread_columns.append(corner + offset)
            spread_weights.append(weight / norm[:, None])
            offset += len(pixels)
        self.squared_norms = torch.from_numpy(squared_norms)
        columns, weights = (torch.from_numpy(np.concatenate(a, 1)) for a in (spread_columns, spread_weights))
        self.spread = sparse_rows(columns, weights, offset)

    def __call__(
        self,
        queries: torch.Tensor | np.ndarray,
        dtype: torch.dtype = torch.float32,
        factors: dict[int, tuple[torch.Tensor, torch.Tensor]] | None = None,
        columns: dict[int, np.ndarray] | None = None,
    ) -> torch.Tensor:
        """(N, P) products of the N pixels' hypercolumns with queries (P, C) (products_and_norms
        without the norms)."""
        return self._products(queries, dtype, factors or {}, None, columns or {})

    def products_and_norms(
        self,
        queries: torch.Tensor | np.ndarray,
        dtype: torch.dtype = torch.float32,
        factors: dict[int, tuple[torch.Tensor, torch.Tensor]] | None = None,
        columns: dict[int, np.ndarray] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """((N, P) products of the N pixels' hypercolumns with queries (P, C), (P,) the queries'
        squared norms), in one pass over the queries (a tensor, or an array whose levels' columns
        are converted to float32 as they are needed); dtype: the precision of the per-level
        products. factors: {level: (coefficients (P, r), basis (r, C_l))} whose product stands for
        those queries' columns of the level (memory_features.imd_level_factors): that level's
        products as (pixels @ basis.T) @ coefficients.T, in float32, its squared norms the
        coefficients' (the basis rows are orthonormal), and its columns of queries are not read.
        columns: {level: (P, C_l)} queries' columns of those levels given apart (e.g. a contiguous
        copy), read instead of queries' own."""
        squared = torch.zeros(len(queries))
        return self._products(queries, dtype, factors or {}, squared, columns or {}), squared

    def _products(
        self,
        queries: torch.Tensor | np.ndarray,
        dtype: torch.dtype,
        factors: dict[int, tuple[torch.Tensor, torch.Tensor]],
        squared: torch.Tensor | None,
        columns: dict[int, np.ndarray],
    ) -> torch.Tensor:
        """The products; each level's squared norms of the queries added to squared unless None."""
        pixel_products = torch.empty(sum(len(f) for f in self.pixel_features), len(queries))
        row = 0
        for level, (block, features) in enumerate(
            zip(self.level_queries(queries, factors, columns), self.pixel_features, strict=True)
        ):
            rows = pixel_products[row : row + len(features)]
            if level in factors:
                coefficients, basis = factors[level]
                torch.matmul(features @ basis.T, coefficients.T, out=rows)
                block = coefficients
            elif dtype == torch.float32:
                torch.matmul(features, block.T, out=rows)
            else:
                rows.copy_(features.to(dtype) @ block.to(dtype).T)
            if squared is not None:
                squared += torch.linalg.vector_norm(block, dim=1).square_()
            row += len(features)
        return self.spread @ pixel_products

    def level_queries(
        self,
        queries: torch.Tensor | np.ndarray,
        factors: dict[int, tuple[torch.Tensor, torch.Tensor]],
        columns: dict[int, np.ndarray],
    ) -> list[torch.Tensor | None]:
        """Each level's columns of queries as float32 (None for a factored level; from columns for
        a level given there), checking the factors' and columns' shapes."""
        blocks, start = [], 0
        for level, channels in enumerate(self.channels):
            if level in factors:
                coefficients, basis = factors[level]
                if basis.shape[1] != channels or len(coefficients) != len(queries):
                    raise PerceptionError(
                        f"factors of level {level} are {tuple(coefficients.shape)} x {tuple(basis.shape)} "
                        f"for {len(queries)} queries of {channels} channels: they must come from the "
                        "same backend's samples (rerun ensure_memory_features)"
                    )
                blocks.append(None)
            elif level in columns:
                block = np.asarray(columns[level])
                if block.shape != (len(queries), channels):
                    raise PerceptionError(
                        f"columns of level {level} are {block.shape} for {len(queries)} queries of "
                        f"{channels} channels: they must come from the same backend's samples"
                    )
                blocks.append(torch.from_numpy(block).float())
            else:
                block = queries[:, start : start + channels]
                blocks.append(
                    block.float() if isinstance(block, torch.Tensor) else torch.from_numpy(block).float()
                )
            start += channels
        return blocks


class EncodedImage:
    """An image after one encoder pass: sample dense features anywhere without re-encoding.

    levels are L2-normalised per level at each sample and concatenated (a hypercolumn), so each
    level weighs the same whatever its channel count.
    """

    def __init__(
        self, levels: list[FeatureLevel], image_shape: tuple[int, int], extras: dict[str, Any] | None = None
    ):
        self.levels = levels
        self.image_shape = image_shape  # (H, W)
        self.extras = extras or {}  # backend-specific results of the same pass (e.g. a semantic encoding)

    @property
    def channels(self) -> int:
        return sum(level.values.shape[0] for level in self.levels)

    def sample(self, uv: np.ndarray) -> np.ndarray:
        """(N, C) float32 hypercolumns at pixels uv (N, 2)."""
        return hypercolumns(self.levels, uv)

    def products(self, uv: np.ndarray) -> HypercolumnProducts:
        """Products of query hypercolumns with this image's at pixels uv (N, 2), without sampling them."""
        return HypercolumnProducts(tuple(self.levels), uv)

    def similarity(self, queries: np.ndarray, uv: np.ndarray) -> torch.Tensor:
        """Cosine similarity (K, N) of query hypercolumns (K, C) with this image's at pixels uv (N, 2).

        Scored at each level's own resolution, then bilinearly upsampled to the pixels: the mean over
        levels of per-level cosines, which is the hypercolumn cosine since its levels are unit vectors
        (REFERENCE section 4: as accurate as sampling every pixel, at a fraction of the cost).
        """
        queries = torch.as_tensor(np.asarray(queries, dtype=np.float32))
        if queries.ndim != 2 or queries.shape[1] != self.channels:
            raise PerceptionError(
                f"query features are {tuple(queries.shape)} but this image has {self.channels} channels: "
                "both must come from the same backend and settings"
            )
        total = torch.zeros(len(queries), len(uv))
        start = 0
        for level in self.levels:
            channels = level.values.shape[0]
            q = functional.normalize(queries[:, start : start + channels], dim=1)
            start += channels
            maps = torch.einsum("kc,chw->khw", q, functional.normalize(level.values, dim=0))
            total += FeatureLevel(level.name, maps, level.stride, level.stride_uv).sample(uv).T
        return total / len(self.levels)

    def dense(
        self, mask: np.ndarray | None, grid: int | tuple[int, int] = 32, margin: float = 0.0
    ) -> DenseFeatures:
        """Features on a grid (rows, cols) of cells over the mask's box (grown by margin)."""
        mask = check_mask(mask, self.image_shape)
        grid_shape = (grid, grid) if isinstance(grid, int) else tuple(grid)
        box = mask_box(mask, margin)
        flat = grid_points(box, grid_shape).reshape(-1, 2)
        u = np.clip(np.round(flat[:, 0]).astype(int), 0, mask.shape[1] - 1)
        v = np.clip(np.round(flat[:, 1]).astype(int), 0, mask.shape[0] - 1)
        cell_mask = mask[v, u].reshape(grid_shape)
        if not cell_mask.any():  # a mask thinner than one cell: keep the cell nearest its centroid
            vm, um = np.nonzero(mask)
            d = np.hypot(flat[:, 0] - um.mean(), flat[:, 1] - vm.mean())
            cell_mask.reshape(-1)[int(np.argmin(d))] = True
        return DenseFeatures(box, cell_mask, tuple(self.levels))


PICKLE_PROTOCOLS = tuple(bytes([0x80, protocol]) for protocol in range(2, 6))


def check_checkpoint_file(path: str | Path, what: str) -> Path:
    """`path` as an existing checkpoint file, PyTorch (zip or legacy pickle: .pt, .pth, .bin) or
    safetensors, judged by its first bytes before any model is built; otherwise WeightsNotFoundError
    (absent) or WeightsFileError (a directory or another kind of file), naming `what` and the file."""
    path = Path(path)
    if not path.exists():
        raise WeightsNotFoundError(f"{what} {path} does not exist")
    if not path.is_file():
        raise WeightsFileError(f"{what} {path} is a directory: pass the checkpoint file itself")
    with open(path, "rb") as file:
        head = file.read(9)
    header_bytes = int.from_bytes(head[:8], "little")
    is_safetensors = head[8:9] == b"{" and 8 + header_bytes <= path.stat().st_size
    if head[:4] == b"PK\x03\x04":  # PyTorch's zip format holds ARCHIVE/data.pkl; an .npz, say, does not
        import zipfile

        try:
            with zipfile.ZipFile(path) as archive:
                names = archive.namelist()
        except zipfile.BadZipFile as error:
            raise WeightsFileError(f"{what} {path} is a damaged zip archive ({error})") from None
        if not any(name.endswith("/data.pkl") for name in names):
            raise WeightsFileError(
                f"{what} {path} is a zip archive but not a PyTorch checkpoint (no data.pkl in it, "
                f"holds {names[:3]}{'...' if len(names) > 3 else ''})"
            )
        return path
    if head[:2] in PICKLE_PROTOCOLS or is_safetensors:
        return path
    raise WeightsFileError(
        f"{what} {path} is not a model checkpoint (its first bytes are {head[:8]!r}): expected a PyTorch "
        ".pt/.pth/.bin or a .safetensors file"
    )


def brief_error(error: BaseException, limit: int = 300) -> str:
    """An exception as one line of at most `limit` characters, its type first (a state dict's
    mismatch lists every key over many lines)."""
    text = f"{type(error).__name__}: {' '.join(str(error).split())}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def local_weights_id(path: str) -> dict[str, str]:
    """Identify local weights (a file or a model directory) for a cache namespace: the resolved path and
    a hash of every file's relative name, size and modification time, so two models in different
    directories, or a directory whose weights or config changed, never share a feature cache."""
    root = Path(path).resolve()
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    digest = hashlib.sha1()
    for file in files:
        stat = file.stat()
        name = "" if file == root else file.relative_to(root).as_posix()
        digest.update(f"{name}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
    return {"path": str(root), "files": digest.hexdigest()[:16]}


class FeatureBackend(ABC):
    """What every backend offers. Subclasses set `name` and `settings` (JSON-serialisable)."""

    name: str = "abstract"
    # The semantic filter's score threshold for this backend's image-text score (authors: 0.1, CLIP)
    # and its de-duplication bound on image-image similarity (authors: 0.8, CLIP).
    semantic_threshold: float = 0.1
    dedup_similarity: float = 0.8

    def __init__(self, settings: dict[str, Any]):
        self.settings = dict(settings)

    @property
    def counters(self) -> LoadCounter:
        """The models this backend loaded itself and its encode() calls (created on first use, as
        subclasses load their models before calling FeatureBackend.__init__)."""
        return self.__dict__.setdefault("_counters", LoadCounter())

    def warm_up(self, image_shape: tuple[int, int]) -> None:
        """Prepare for encoding images of about this (H, W) before the first query needs it (the
        default: nothing; a backend whose first pass is much slower than the next overrides it)."""
        return None

    def components(self) -> tuple[FeatureBackend, ...]:
        """The backends this one is built from (a semantic companion; DIFT inside SD-DINOv2)."""
        return ()

    def load_counts(self) -> tuple[int, int]:
        """(model loads, feature extractions) of this backend and its components, each counted once."""
        backends: dict[int, FeatureBackend] = {}
        pending: list[FeatureBackend] = [self]
        while pending:
            backend = pending.pop()
            if id(backend) not in backends:
                backends[id(backend)] = backend
                pending.extend(backend.components())
        counts = [backend.counters.snapshot() for backend in backends.values()]
        return sum(loads for loads, _ in counts), sum(extractions for _, extractions in counts)

    @property
    def settings_key(self) -> str:
        """Namespace of this backend's feature caches: name plus a hash of its settings."""
        text = json.dumps({"name": self.name, **self.settings}, sort_keys=True)
        return f"{self.name}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"

    def encode(self, image: np.ndarray) -> EncodedImage:
        """One encoder pass over an (H, W, 3) uint8 RGB image (counted as a feature extraction)."""
        image = check_image(image)
        self.counters.feature_extractions += 1
        with torch.inference_mode():
            return self._encode(image)

    @abstractmethod
    def _encode(self, image: np.ndarray) -> EncodedImage: ...

    def level_channels(self) -> tuple[int, ...]:
        """The channel count of each level of this backend's encodings (the blocks of its
        hypercolumns), from one pass over a small blank image the first time (not counted as a
        feature extraction)."""
        if "_level_channels" not in self.__dict__:
            with torch.inference_mode():
                encoded = self._encode(np.zeros((64, 64, 3), np.uint8))
            self._level_channels = tuple(level.values.shape[0] for level in encoded.levels)
        return self._level_channels

    @abstractmethod
    def embed_encoded(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        """(D,) unit global embedding of the masked object from an encoded image."""

    @abstractmethod
    def text_embedding(self, text: str) -> np.ndarray:
        """(D',) unit text embedding."""

    @abstractmethod
    def semantic_vector(self, encoded: EncodedImage, mask: np.ndarray | None) -> np.ndarray:
        """What the image-text score needs of an image (cached per memory record, so the score for any
        text needs no re-encoding): e.g. class probabilities (ConSE) or a joint-space embedding (CLIP)."""

    @abstractmethod
    def score_semantic(self, semantic: np.ndarray, text: str) -> float:
        """Image-text similarity s(I, N) from an image's semantic_vector and a text."""

    def score_semantic_many(self, semantic: np.ndarray, text: str) -> np.ndarray:
        """(N,) scores of N images' semantic vectors (N, S) against one text (backends may batch it)."""
        return np.array([self.score_semantic(row, text) for row in semantic], dtype=np.float32)

    def semantic_keys(self, semantic: np.ndarray) -> np.ndarray:
        """What of N semantic vectors (N, S) the scores against any text need, computed once per
        memory (a backend may reduce them, e.g. ConSE to its concept vectors); default: themselves."""
        return np.asarray(semantic, dtype=np.float32)

    def score_semantic_keys(self, keys: np.ndarray, text: str) -> np.ndarray:
        """(N,) score_semantic_many of the semantic vectors whose semantic_keys are keys (N, K)."""
        return self.score_semantic_many(keys, text)

    def score_encoded(self, encoded: EncodedImage, mask: np.ndarray | None, text: str) -> float:
        return self.score_semantic(self.semantic_vector(encoded, mask), text)

    def dense_features(self, image: np.ndarray, mask: np.ndarray | None, grid: int = 32) -> DenseFeatures:
        return self.encode(image).dense(mask, grid)

    def global_embedding(self, image: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        return self.embed_encoded(self.encode(image), mask)

    def image_text_score(self, image: np.ndarray, text: str, mask: np.ndarray | None = None) -> float:
        return self.score_encoded(self.encode(image), mask, text)
