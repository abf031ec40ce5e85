"""Features of memory records, computed once per backend and cached in the store.

The cache namespace (feature_namespace) is the backend's settings_key and FEATURES_VERSION, so
changing a backend setting never mixes features. Per record it holds what a query needs, so a query
never re-encodes the memory:
- "global": (D,) unit image embedding (semantic filtering, image-image term);
- "semantic": the backend's semantic vector (image-text term for ANY object name);
- "imd_features": (P, C) float16 dense features at P fixed random mask cells of a 32x32 grid over the
  mask's box (geometric retrieval; REFERENCE section 7: P = 256 keeps rank correlation 0.99);
- "silhouette": (32, 32) float32, the mask on that grid (silhouette-overlap score);
- "waypoint_features": (K, C) float16 dense features at the record's waypoints (2D transfer);
- "context_uv", "context_features": (P, 2) float32 pixels and (P, C) float16 features of up to
  CONTEXT_SAMPLES mask pixels around the contact (a CONTEXT_STEP_PX grid within CONTEXT_RADIUS_PX):
  the correspondences a local map around the contact is fitted to (2D transfer).
The "global" and "semantic" rows of every record are also kept as store indexes, and every record's
"imd_features" (zero-padded to IMD_SAMPLES rows, with their count), "silhouette", IMD
representatives (imd_representatives: the samples IMD's coarse stage measures, their weights and a
contiguous copy of their rows), the samples' squared norms, the wide levels' samples factored
(imd_level_factors) and a contiguous copy of the narrow levels' columns (with the factors, what the
exact stage multiplies) in one store pack (IMD_PACK), memory-mapped by a query: geometric retrieval
reads 30 records' arrays as rows of a few files instead of opening 30 .npz files, and where the wide
levels are factored never the whole (P, C) samples (so a read from disk brings in what IMD
multiplies, not 0.9 MB a record). The namespace carries FEATURES_VERSION, so a store cached before a
feature was added is cached again; a pack missing an array is written again.
"""

from __future__ import annotations

import hashlib
import logging
import math
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from functools import partial

import numpy as np

from ram_drake.memory.record import AffordanceRecord
from ram_drake.memory.store import MemoryStoreError
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import FeatureBackend
from ram_drake.perception.index import EmbeddingIndex, top_k

logger = logging.getLogger(__name__)

IMD_GRID = 32
IMD_SAMPLES = 256
CONTEXT_RADIUS_PX = 48.0  # record pixels (records are 384 px object-centric crops)
CONTEXT_STEP_PX = 4
CONTEXT_SAMPLES = 96
FEATURES_VERSION = "f2"  # bump when the cached arrays change
FEATURE_NAMES = (
    "global",
    "semantic",
    "imd_features",
    "silhouette",
    "waypoint_features",
    "context_uv",
    "context_features",
)
INDEX_NAMES = ("global", "semantic")
IMD_NAMES = ("imd_features", "silhouette")  # what geometric retrieval reads of a record's file
# Derived from a record's imd_features (kept in the pack, else computed when read): the samples that
# stand for the others in IMD's coarse stage, the share of the samples each stands for, each
# sample's squared norm (what IMD's distances need besides the products) and the representatives'
# rows of imd_features (IMD_REPRESENTATIVES, C), which the pack keeps contiguous.
IMD_DERIVED_NAMES = ("imd_representatives", "imd_weights", "imd_squared_norms", "imd_representative_samples")
IMD_REPRESENTATIVES = 16
REPRESENTATIVE_ITERATIONS = 10  # k-means steps choosing them
# A wide level's samples lie near a space of few dimensions (the map pixels they are interpolated
# from: a 384-pixel record's stride-32 levels have about 72), so the pack keeps them factored,
# coefficients (P, r) times a basis (r, C_l): IMD's products with them cost r (C_l + P) per target
# pixel instead of P C_l (imd_level_factors).
IMD_FACTORS = "imd_factors"  # what a record's dense arrays from the pack hold them as
# {level: (P, C_l)} the samples' columns of the levels too narrow to factor, from the pack's contiguous
# copy of them: the exact stage reads those and the factors, never the whole (P, C) samples.
IMD_NARROW = "imd_narrow_samples"
IMD_FACTOR_MIN_CHANNELS = 256  # levels this wide are factored ...
IMD_FACTOR_RANK = 64  # ... when their samples have at most this rank (else: products with the samples)
IMD_FACTOR_TOLERANCE = 1e-3  # singular values below this share of the largest (float16's rounding) dropped
IMD_PACK = "imd"  # the store pack of every record's IMD arrays (IMD_PACK_ARRAYS, and the factors')
IMD_PACK_ARRAYS = (
    "features",
    "count",
    "silhouette",
    "representatives",
    "weights",
    "squared_norms",
    "representative_samples",
    "level_channels",
)
CACHE_BATCH_RECORDS = 32  # records encoded between progress reports (and per worker task)
KEY_BATCH_ROWS = 4096  # semantic vectors reduced to keys at a time
DENSE_CACHE_RECORDS = 4096  # records whose dense arrays a MemoryFeatures keeps in memory (~1 MB each)


def feature_namespace(backend: FeatureBackend) -> str:
    """The store namespace of a backend's caches: its settings_key and the cache format version."""
    return f"{backend.settings_key}-{FEATURES_VERSION}"


def contact_context_pixels(
    mask: np.ndarray,
    contact_uv: np.ndarray,
    rng: np.random.Generator,
    radius: float = CONTEXT_RADIUS_PX,
    step: int = CONTEXT_STEP_PX,
    samples: int = CONTEXT_SAMPLES,
) -> np.ndarray:
    """(P, 2) pixels (u, v) of the mask on a step-pixel grid within radius of the contact (the contact
    itself first), at most `samples` of them (a random subset, the contact always kept)."""
    height, width = mask.shape
    u0, v0 = np.round(np.asarray(contact_uv, dtype=float)).astype(int)
    offsets = np.arange(-int(radius // step) * step, int(radius) + 1, step)
    du, dv = (grid.reshape(-1) for grid in np.meshgrid(offsets, offsets))
    keep = (np.hypot(du, dv) <= radius) & ((du != 0) | (dv != 0))
    u, v = u0 + du[keep], v0 + dv[keep]
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v = u[inside], v[inside]
    on_mask = np.asarray(mask, dtype=bool)[v, u]
    pixels = np.stack([u[on_mask], v[on_mask]], axis=1)
    if len(pixels) > samples - 1:
        pixels = pixels[np.sort(rng.choice(len(pixels), samples - 1, replace=False))]
    contact = np.clip([u0, v0], 0, [width - 1, height - 1])
    return np.concatenate([contact[None], pixels]).astype(np.float32)


def record_sample_seed(record_id: str) -> int:
    """A seed fixed by the record id, so the cached sample cells never depend on cache order."""
    return int.from_bytes(hashlib.sha1(record_id.encode()).digest()[:4], "little")


def compute_record_features(
    backend: FeatureBackend, record: AffordanceRecord, image: np.ndarray, mask: np.ndarray
) -> dict[str, np.ndarray]:
    """The cached arrays of one record (one encoder pass over its image)."""
    encoded = backend.encode(image)
    grid = encoded.dense(mask, IMD_GRID)
    cells = np.flatnonzero(grid.cell_mask)
    rng = np.random.default_rng(record_sample_seed(record.record_id))
    if len(cells) > IMD_SAMPLES:
        cells = np.sort(rng.choice(cells, IMD_SAMPLES, replace=False))
    flat = grid.features.reshape(-1, grid.features.shape[2])
    context_uv = contact_context_pixels(mask, record.contact, rng)
    return {
        "global": backend.embed_encoded(encoded, mask).astype(np.float32),
        "semantic": np.asarray(backend.semantic_vector(encoded, mask), dtype=np.float32),
        "imd_features": flat[cells].astype(np.float16),
        "silhouette": grid.cell_mask.astype(np.float32),
        "waypoint_features": encoded.sample(record.waypoints).astype(np.float16),
        "context_uv": context_uv,
        "context_features": encoded.sample(context_uv).astype(np.float16),
    }


def imd_representatives(
    samples: np.ndarray, count: int = IMD_REPRESENTATIVES
) -> tuple[np.ndarray, np.ndarray]:
    """(indices (count,) int16, weights (count,) float32): `count` of a record's IMD samples (P, C)
    that stand for all of them, and the share of the samples each stands for (summing to 1).

    k-means over the samples (k-means++ seeds from a fixed random stream, REPRESENTATIVE_ITERATIONS
    Lloyd steps); each cluster is represented by its member nearest its centre, weighted by its
    size. As a sample's distance to its nearest target feature moves by at most the sample's own
    move (the triangle inequality), sum_j w_j d(representative_j) estimates IMD = mean_p d(s_p) to
    within the mean distance of the samples to their representatives: on 60 synthetic queries of 30
    candidates each, 16 representatives ranked the candidates as close to exact IMD as every 8th
    sample (32) did (the exact best 5 within the estimate's best 8 in 59 queries both). Fewer samples
    than count: every sample, equally weighted; the unused entries have weight 0."""
    points = np.asarray(samples, dtype=np.float32)
    indices = np.zeros(count, np.int16)
    weights = np.zeros(count, np.float32)
    if len(points) <= count:
        indices[: len(points)] = np.arange(len(points))
        weights[: len(points)] = 1.0 / max(len(points), 1)
        return indices, weights
    squared = np.einsum("pc,pc->p", points, points)

    def squared_distances(centres: np.ndarray) -> np.ndarray:  # (P, k)
        return squared[:, None] - 2.0 * points @ centres.T + np.einsum("kc,kc->k", centres, centres)

    rng = np.random.default_rng(0)
    chosen = [int(rng.integers(len(points)))]
    nearest = np.maximum(squared_distances(points[chosen])[:, 0], 0.0)
    for _ in range(count - 1):  # k-means++: the next seed drawn in proportion to squared distance
        chosen.append(int(rng.choice(len(points), p=nearest / nearest.sum())))
        nearest = np.minimum(nearest, np.maximum(squared_distances(points[chosen[-1:]])[:, 0], 0.0))
    centres = points[chosen]
    labels = np.full(len(points), -1)
    for _ in range(REPRESENTATIVE_ITERATIONS):
        distances = squared_distances(centres)
        previous, labels = labels, distances.argmin(1)
        if np.array_equal(labels, previous):
            break
        members = np.eye(count, dtype=np.float32)[labels]  # (P, k) one-hot
        sizes = members.sum(0)
        centres = np.where(sizes[:, None] > 0, members.T @ points / np.maximum(sizes, 1)[:, None], centres)
    else:
        distances = squared_distances(centres)
        labels = distances.argmin(1)
    for cluster in np.unique(labels):
        members = np.flatnonzero(labels == cluster)
        indices[cluster] = members[np.argmin(distances[members, cluster])]
        weights[cluster] = len(members) / len(points)
    return indices, weights


def imd_level_factors(
    samples: np.ndarray, level_channels: Sequence[int]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{level index: (coefficients (P, r), basis (r, C_l)) float32} for the levels of at least
    IMD_FACTOR_MIN_CHANNELS channels whose columns of the samples (P, sum C_l) have at most
    IMD_FACTOR_RANK singular values above IMD_FACTOR_TOLERANCE of the largest: coefficients @ basis
    is those columns to within the samples' float16 rounding. From the eigenvectors of the
    samples' Gram matrix (float64), a fifth of an SVD's time."""
    points = np.asarray(samples, dtype=np.float64)
    factors = {}
    starts = np.cumsum([0, *level_channels])
    for level, channels in enumerate(level_channels):
        if channels < IMD_FACTOR_MIN_CHANNELS or not len(points):
            continue
        block = points[:, starts[level] : starts[level] + channels]
        eigenvalues, vectors = np.linalg.eigh(block @ block.T)  # ascending
        singular = np.sqrt(np.maximum(eigenvalues[::-1], 0.0))
        rank = int((singular > IMD_FACTOR_TOLERANCE * singular[0]).sum()) if singular[0] > 0 else 0
        if 0 < rank <= IMD_FACTOR_RANK:
            vectors = vectors[:, ::-1][:, :rank]
            basis = (vectors.T @ block) / singular[:rank, None]
            factors[level] = ((vectors * singular[:rank]).astype(np.float32), basis.astype(np.float32))
    return factors


def ensure_memory_features(
    store,
    backend: FeatureBackend,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
    backend_factory: Callable[[], FeatureBackend] | None = None,
    batch_size: int = CACHE_BATCH_RECORDS,
) -> int:
    """Compute and cache the features of every record that lacks them, and extend the indexes.

    store: a ram_drake.memory.store.MemoryStore. A record counts as cached when it is in the
    namespace's "global" index or its feature file is complete, so a build that was interrupted
    resumes where it stopped. Missing records are encoded in batches of batch_size, progress(done,
    total) after each (None: silent); with workers > 1, batches go to that many processes, each
    with its own backend from backend_factory (a picklable callable, e.g.
    functools.partial(make_backend, name)), whose settings must be backend's. Returns how many
    records were encoded.
    """
    if workers < 1 or batch_size < 1:
        raise PerceptionError(f"workers and batch_size must be at least 1, got {workers} and {batch_size}")
    if workers > 1 and backend_factory is None:
        raise PerceptionError("parallel feature caching needs a backend_factory that worker processes call")
    namespace = feature_namespace(backend)
    records = store.records()
    indexes = {name: store.read_index(namespace, name) for name in INDEX_NAMES}
    rows: dict[str, dict[str, np.ndarray]] = {}
    if all(index is not None for index in indexes.values()):
        ids = indexes["global"][0]
        for position, record_id in enumerate(ids):
            rows[record_id] = {name: indexes[name][1][position] for name in INDEX_NAMES}
    missing = []
    for record in records:
        if record.record_id in rows:
            continue
        arrays = store.read_features(namespace, record.record_id)
        if arrays is not None and set(FEATURE_NAMES) <= set(arrays):  # written before an interruption
            rows[record.record_id] = {name: arrays[name] for name in INDEX_NAMES}
        else:
            missing.append(record.record_id)
    batches = [missing[start : start + batch_size] for start in range(0, len(missing), batch_size)]
    done = 0
    for batch_rows in _encoded_batches(store, backend, batches, workers, backend_factory):
        rows.update(batch_rows)
        done += len(batch_rows)
        if progress is not None:
            progress(done, len(missing))
    ids = [record.record_id for record in records]
    if missing or any(index is None or index[0] != ids for index in indexes.values()):
        for name in INDEX_NAMES:
            matrix = np.stack([rows[i][name] for i in ids]) if ids else np.zeros((0, 1), np.float32)
            store.write_index(namespace, name, ids, matrix)
    pack = read_imd_pack(store, namespace)
    if ids and (pack is None or pack[0] != ids):
        try:
            write_imd_pack(store, namespace, ids, pack, backend.level_channels())
        except OSError as error:  # e.g. a read-only copy of a memory: queries read the records' files
            logger.warning(
                "memory %s: IMD pack not written (%s); queries read each record's file", store.root, error
            )
    return len(missing)


def incomplete_cache(record_id: str, namespace: str) -> PerceptionError:
    return PerceptionError(
        f"record {record_id} has no complete feature cache in {namespace}: "
        "rerun ensure_memory_features(store, backend)"
    )


def read_imd_pack(store, namespace: str) -> tuple[list[str], dict[str, np.ndarray]] | None:
    """The namespace's IMD pack (record ids, memory-mapped arrays), or None if absent or unreadable
    (ensure_memory_features writes it again)."""
    try:
        pack = store.read_pack(namespace, IMD_PACK)
    except MemoryStoreError:
        return None
    if pack is None or not set(IMD_PACK_ARRAYS) <= set(pack[1]):
        return None  # absent, or written before an array was added: written again
    level_channels = pack[1]["level_channels"][0]
    levels = factored_levels(level_channels)
    if not all(f"{name}{level}" in pack[1] for level in levels for name in ("coefficients", "basis", "rank")):
        return None
    if narrow_levels(level_channels) and "narrow_samples" not in pack[1]:
        return None
    return pack


def factored_levels(level_channels: Sequence[int]) -> list[int]:
    """The levels whose samples the pack keeps factored when their rank allows (imd_level_factors)."""
    return [level for level, channels in enumerate(level_channels) if channels >= IMD_FACTOR_MIN_CHANNELS]


def narrow_levels(level_channels: Sequence[int]) -> list[tuple[int, slice, slice]]:
    """(level, its columns in the samples, its columns in the pack's "narrow_samples") of the levels
    too narrow to factor, in level order: the one place that lays out "narrow_samples"."""
    starts = np.cumsum([0, *level_channels]).tolist()
    levels, packed = [], 0
    for level, channels in enumerate(level_channels):
        if channels < IMD_FACTOR_MIN_CHANNELS:
            levels.append((level, slice(starts[level], starts[level + 1]), slice(packed, packed + channels)))
            packed += channels
    return levels


def narrow_columns(level_channels: Sequence[int]) -> np.ndarray:
    """The samples' columns of the narrow levels, in order: the pack's "narrow_samples" columns."""
    return np.concatenate(
        [np.arange(columns.start, columns.stop) for _, columns, _ in narrow_levels(level_channels)]
        or [np.zeros(0, np.int64)]
    )


def unpack_imd_row(arrays: dict[str, np.ndarray], k: int) -> dict:
    """Row k of an IMD pack as a record's arrays: imd_features, silhouette, the representatives (their
    indices, weights and rows), the squared norms, "imd_factors" ({level: (coefficients, basis)}) of
    the levels factored and "imd_narrow_samples" ({level: (P, C_l)}) of the narrow ones: float16
    views, read from disk only as they are used."""
    count = int(arrays["count"][k])
    level_channels = arrays["level_channels"][k]
    narrow = {
        level: arrays["narrow_samples"][k, :count, packed]
        for level, _, packed in narrow_levels(level_channels)
    }
    factors = {}
    for level in factored_levels(level_channels):
        rank = int(arrays[f"rank{level}"][k])
        if rank:
            factors[level] = (
                arrays[f"coefficients{level}"][k, :count, :rank],
                arrays[f"basis{level}"][k, :rank],
            )
    return {
        "imd_features": arrays["features"][k, :count],
        "silhouette": arrays["silhouette"][k].astype(np.float32),
        "imd_representatives": arrays["representatives"][k],
        "imd_weights": arrays["weights"][k],
        "imd_squared_norms": arrays["squared_norms"][k, :count],
        "imd_representative_samples": arrays["representative_samples"][k],
        IMD_FACTORS: factors,
        IMD_NARROW: narrow,
    }


def write_imd_pack(
    store,
    namespace: str,
    ids: list[str],
    earlier: tuple[list[str], dict[str, np.ndarray]] | None,
    level_channels: Sequence[int],
) -> None:
    """Pack the IMD arrays of records ids (in that order): rows of an earlier pack (of the same
    levels) are copied, the others read from the records' feature files, their representatives and
    factors computed. level_channels: the backend's (FeatureBackend.level_channels)."""
    earlier_ids, earlier_arrays = earlier or ([], {})
    if earlier_ids and list(earlier_arrays["level_channels"][0]) != list(level_channels):
        earlier_ids = []
    earlier_position = {record_id: k for k, record_id in enumerate(earlier_ids)}
    levels = factored_levels(level_channels)

    def record_arrays(record_id: str) -> dict:
        if record_id in earlier_position:
            return unpack_imd_row(earlier_arrays, earlier_position[record_id])
        arrays = store.read_features(namespace, record_id, IMD_NAMES)
        if arrays is None or not set(IMD_NAMES) <= set(arrays):
            raise incomplete_cache(record_id, namespace)
        samples = arrays["imd_features"]
        factors = imd_level_factors(samples, level_channels)
        return {**arrays, **derived_imd_arrays(samples), IMD_FACTORS: factors}

    channels = sum(level_channels)
    narrow = narrow_columns(level_channels)

    def rows() -> Iterator[dict[str, np.ndarray]]:
        for record_id in ids:
            arrays = record_arrays(record_id)
            samples = arrays["imd_features"]
            if samples.shape[1] != channels:
                raise PerceptionError(
                    f"record {record_id}'s IMD features have {samples.shape[1]} channels, not the "
                    f"backend's {channels}: rerun ensure_memory_features(store, backend)"
                )
            row = {
                "features": np.zeros((IMD_SAMPLES, channels), np.float16),
                "count": len(samples),
                "silhouette": arrays["silhouette"],
                "representatives": arrays["imd_representatives"],
                "weights": arrays["imd_weights"],
                "squared_norms": np.zeros(IMD_SAMPLES, np.float32),
                "representative_samples": arrays["imd_representative_samples"],
                "level_channels": np.asarray(level_channels, np.int32),
            }
            row["features"][: len(samples)] = samples
            row["squared_norms"][: len(samples)] = arrays["imd_squared_norms"]
            if len(narrow):
                row["narrow_samples"] = np.zeros((IMD_SAMPLES, len(narrow)), np.float16)
                row["narrow_samples"][: len(samples)] = np.asarray(samples)[:, narrow]
            for level in levels:
                coefficients = np.zeros((IMD_SAMPLES, IMD_FACTOR_RANK), np.float16)
                basis = np.zeros((IMD_FACTOR_RANK, level_channels[level]), np.float16)
                rank = 0
                if level in arrays[IMD_FACTORS]:
                    factor_coefficients, factor_basis = arrays[IMD_FACTORS][level]
                    rank = factor_basis.shape[0]
                    coefficients[: len(samples), :rank] = factor_coefficients
                    basis[:rank] = factor_basis
                row |= {f"coefficients{level}": coefficients, f"basis{level}": basis, f"rank{level}": rank}
            yield row

    layout = {
        "features": ((IMD_SAMPLES, channels), np.float16),
        "count": ((), np.int32),
        "silhouette": ((IMD_GRID, IMD_GRID), np.uint8),
        "representatives": ((IMD_REPRESENTATIVES,), np.int16),
        "weights": ((IMD_REPRESENTATIVES,), np.float32),
        "squared_norms": ((IMD_SAMPLES,), np.float32),
        "representative_samples": ((IMD_REPRESENTATIVES, channels), np.float16),
        "level_channels": ((len(level_channels),), np.int32),
    }
    if len(narrow):
        layout["narrow_samples"] = ((IMD_SAMPLES, len(narrow)), np.float16)
    for level in levels:
        layout[f"coefficients{level}"] = ((IMD_SAMPLES, IMD_FACTOR_RANK), np.float16)
        layout[f"basis{level}"] = ((IMD_FACTOR_RANK, level_channels[level]), np.float16)
        layout[f"rank{level}"] = ((), np.int16)
    store.write_pack(namespace, IMD_PACK, ids, layout, rows())


def derived_imd_arrays(samples: np.ndarray) -> dict[str, np.ndarray]:
    """The IMD_DERIVED_NAMES arrays of a record's imd_features (P, C): imd_representatives', (P,)
    float32 the samples' squared norms, and the representatives' rows of samples."""
    points = np.asarray(samples, dtype=np.float32)
    indices, weights = imd_representatives(points)
    squared_norms = np.einsum("pc,pc->p", points, points)
    rows = np.asarray(samples)[indices]
    return dict(zip(IMD_DERIVED_NAMES, (indices, weights, squared_norms, rows), strict=True))


def cache_record_features(store, backend: FeatureBackend, record_ids: list[str]) -> dict[str, dict]:
    """Compute and write the feature files of these records; their index rows by record id."""
    namespace = feature_namespace(backend)
    rows = {}
    for record_id in record_ids:
        record = store.get(record_id)
        arrays = compute_record_features(backend, record, store.load_image(record), store.load_mask(record))
        store.write_features(namespace, record_id, arrays)
        rows[record_id] = {name: arrays[name] for name in INDEX_NAMES}
    return rows


def _encoded_batches(store, backend, batches, workers, backend_factory) -> Iterator[dict[str, dict]]:
    """Each batch's index rows, in order, as it is cached (here, or in worker processes)."""
    if workers == 1 or len(batches) <= 1:
        for batch in batches:
            yield cache_record_features(store, backend, batch)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # torch's thread pools do not survive a fork
    setup = (backend_factory, feature_namespace(backend))
    with context.Pool(min(workers, len(batches)), _start_cache_worker, setup) as pool:
        yield from pool.imap(partial(_cache_in_worker, str(store.root)), batches)


_WORKER_BACKEND: list[FeatureBackend] = []  # the backend of a feature-caching worker process


def _start_cache_worker(backend_factory: Callable[[], FeatureBackend], namespace: str) -> None:
    import torch

    torch.set_num_threads(1)
    backend = backend_factory()
    if feature_namespace(backend) != namespace:
        raise PerceptionError(
            f"backend_factory made a backend caching into {feature_namespace(backend)}, not {namespace}: "
            "it must make the backend whose features are cached"
        )
    _WORKER_BACKEND.append(backend)


def _cache_in_worker(root: str, record_ids: list[str]) -> dict[str, dict]:
    from ram_drake.memory.store import MemoryStore

    return cache_record_features(MemoryStore.open(root, check_files=False), _WORKER_BACKEND[0], record_ids)


def fraction_of_rows(record_ids: Sequence[str], fraction: float) -> np.ndarray:
    """Indices (ascending) of the ceil(fraction * n) records (at least one) of one task's record ids
    kept by a memory fraction: those first in the order of a hash of their ids, so the subset is the
    same in every run and a smaller fraction's subset lies inside a larger one's."""
    if fraction >= 1.0:
        return np.arange(len(record_ids))
    ranked = sorted(range(len(record_ids)), key=lambda i: hashlib.sha1(record_ids[i].encode()).digest())
    return np.sort(np.array(ranked[: max(1, math.ceil(fraction * len(record_ids) - 1e-9))], dtype=np.int64))


class RowIds(Sequence[str]):
    """The record ids of some memory rows, looked up as they are read (a task of a large memory has
    1e5 rows: a query should not spell out, or even sort, every one). parts: ascending, disjoint
    arrays of positions (e.g. one per task), read in ascending order. Equal to any sequence of the
    same ids."""

    def __init__(self, memory: MemoryRows, parts: Sequence[np.ndarray]):
        self.memory = memory
        self._parts = [np.asarray(part, dtype=np.int64) for part in parts]
        self._positions: np.ndarray | None = None

    @property
    def positions(self) -> np.ndarray:
        if self._positions is None:
            self._positions = merge_ascending(self._parts)
        return self._positions

    def __len__(self) -> int:
        return sum(len(part) for part in self._parts)

    def __getitem__(self, item):
        if isinstance(item, slice):
            return self.memory.record_ids(self.positions[item])
        return self.memory.record_ids(self.positions[[item]])[0]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"RowIds({len(self)} records)"


class MemoryRows(ABC):
    """What retrieval reads of a memory whose records are rows 0..N-1: each row's task and object
    name, its global embedding and semantic keys (read by positions), its dense arrays and its
    record (by record id), and per task an EmbeddingIndex over the task's global embeddings (built
    on first use).
    """

    def __init__(self, row_tasks: np.ndarray, tasks: list[str], object_names: list[str], dimension: int):
        """row_tasks: (N,) each row's index into tasks (distinct task texts); dimension: of the
        global embeddings."""
        self.tasks = list(tasks)
        self.object_names = sorted(set(object_names))
        self.dimension = dimension
        self._task_rows = {task: np.flatnonzero(row_tasks == i) for i, task in enumerate(self.tasks)}
        self._kept_rows: dict[tuple[str, float], np.ndarray] = {}
        self._indexes: dict[tuple[str, float], EmbeddingIndex] = {}

    def __len__(self) -> int:
        return sum(len(rows) for rows in self._task_rows.values())

    @abstractmethod
    def record_ids(self, positions: np.ndarray) -> list[str]:
        """The record ids of rows at positions."""

    @abstractmethod
    def global_rows(self, positions: np.ndarray) -> np.ndarray:
        """(n, D) float32 unit global embeddings of rows at positions."""

    @abstractmethod
    def semantic_keys(self, positions: np.ndarray) -> np.ndarray:
        """The backend's semantic_keys of the semantic vectors of rows at positions."""

    @abstractmethod
    def record(self, record_id: str) -> AffordanceRecord:
        """The record with that id."""

    @abstractmethod
    def dense(self, record_id: str, names: Sequence[str] = FEATURE_NAMES) -> dict[str, np.ndarray]:
        """The record's cached arrays of these names (imd_features, silhouette, waypoint_features,
        ...; at least those: arrays read before may come along)."""

    def task_rows(self, task: str, fraction: float = 1.0) -> np.ndarray:
        """(n,) ascending positions of the task's rows that a memory fraction keeps
        (fraction_of_rows over the task's record ids)."""
        key = (task, fraction)
        if key not in self._kept_rows:
            rows = self._task_rows[task]
            self._kept_rows[key] = rows[fraction_of_rows(RowIds(self, [rows]), fraction)]
        return self._kept_rows[key]

    def task_index(self, task: str, fraction: float = 1.0) -> EmbeddingIndex:
        """The EmbeddingIndex over task_rows(task, fraction), built the first time it is asked for."""
        key = (task, fraction)
        if key not in self._indexes:
            self._indexes[key] = EmbeddingIndex(
                self.task_rows(task, fraction), self.global_rows, self.dimension
            )
        return self._indexes[key]

    def shortlist(
        self, tasks: Sequence[str], fraction: float, query: np.ndarray, size: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ascending positions (n,), their global embeddings (n, D)) of the `size` rows of the tasks
        (as a memory fraction keeps them) whose global embeddings are the most similar to query
        (inner product), or of all of them when they are no more; ties go to the lower position."""
        rows = [self.task_rows(task, fraction) for task in tasks]
        if sum(len(r) for r in rows) <= size:
            positions = merge_ascending(rows)
            return positions, self.global_rows(positions)
        found = [self.task_index(task, fraction).search(query, size) for task in tasks]
        if len(found) == 1:  # already the task's best rows in ascending position
            positions, _, embeddings = found[0]
            return positions, embeddings
        positions, scores, embeddings = (np.concatenate(parts) for parts in zip(*found, strict=True))
        kept = top_k(np.arange(len(positions)), scores, size)[0]
        kept = kept[np.argsort(positions[kept], kind="stable")]
        return positions[kept], embeddings[kept]


def merge_ascending(parts: Sequence[np.ndarray]) -> np.ndarray:
    """The union of ascending, disjoint position arrays, ascending."""
    if len(parts) == 1:
        return parts[0]
    return np.sort(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)


class MemoryFeatures(MemoryRows):
    """A store's cached features for one backend, as a query reads them.

    The global and semantic indexes are loaded once, each as one contiguous float32 matrix; the
    dense arrays of a record are read from the store the first time a query needs them and kept
    (the DENSE_CACHE_RECORDS most recently used). Call ensure_memory_features first.
    """

    def __init__(self, store, backend: FeatureBackend):
        self.store = store
        self.namespace = feature_namespace(backend)
        self.records = store.records()
        self._ids = [r.record_id for r in self.records]
        matrices = {}
        for name in INDEX_NAMES:
            index = store.read_index(self.namespace, name)
            if index is None or index[0] != self._ids:
                raise PerceptionError(
                    f"memory {store.root} has no up-to-date {name!r} feature index for backend "
                    f"{backend.settings_key}: run ensure_memory_features(store, backend) first"
                )
            matrices[name] = np.ascontiguousarray(index[1], dtype=np.float32)
        self.global_embeddings = matrices["global"]  # (N, D)
        self.semantic_vectors = matrices["semantic"]  # (N, S)
        batches = range(0, len(self.semantic_vectors), KEY_BATCH_ROWS)
        keys = [
            backend.semantic_keys(self.semantic_vectors[start : start + KEY_BATCH_ROWS]) for start in batches
        ]
        self.semantic_key_rows = np.concatenate(keys) if keys else np.zeros((0, 1), np.float32)  # (N, K)
        tasks = sorted({r.task for r in self.records})
        code = {task: i for i, task in enumerate(tasks)}
        row_tasks = np.array([code[r.task] for r in self.records], dtype=np.int64)
        dimension = self.global_embeddings.shape[1]
        super().__init__(row_tasks, tasks, [r.object_name for r in self.records], dimension)
        self._dense: OrderedDict[str, dict[str, np.ndarray]] = OrderedDict()
        pack = read_imd_pack(store, self.namespace)
        self._pack = pack[1] if pack is not None and pack[0] == self._ids else None
        self._position = {record_id: k for k, record_id in enumerate(self._ids)}

    def record_ids(self, positions: np.ndarray) -> list[str]:
        return [self._ids[i] for i in np.asarray(positions).tolist()]

    def global_rows(self, positions: np.ndarray) -> np.ndarray:
        return self.global_embeddings[positions]

    def semantic_keys(self, positions: np.ndarray) -> np.ndarray:
        return self.semantic_key_rows[positions]

    def record(self, record_id: str) -> AffordanceRecord:
        return self.store.get(record_id)

    def dense(self, record_id: str, names: Sequence[str] = FEATURE_NAMES) -> dict[str, np.ndarray]:
        """Only the arrays not read before are read: IMD's from the pack (geometric retrieval
        reads them for 30 records), the rest from the record's file (transfer reads them for 5).
        IMD_DERIVED_NAMES come from the pack, or without one are computed from imd_features;
        IMD_FACTORS ({level: (coefficients, basis)}) and IMD_NARROW come along from the pack only."""
        arrays = self._dense.pop(record_id, {})
        imd_names = (*IMD_NAMES, *IMD_DERIVED_NAMES)
        if self._pack is not None and any(name in imd_names and name not in arrays for name in names):
            arrays = {**arrays, **unpack_imd_row(self._pack, self._position[record_id])}
        derived = any(name in IMD_DERIVED_NAMES and name not in arrays for name in names)
        wanted = [*names, "imd_features"] if derived else names
        missing = [name for name in wanted if name not in arrays and name not in IMD_DERIVED_NAMES]
        if missing:
            read = self.store.read_features(self.namespace, record_id, missing)
            if read is None or not set(missing) <= set(read):
                raise incomplete_cache(record_id, self.namespace)
            arrays = {**arrays, **read}
        if derived:
            arrays = {**arrays, **derived_imd_arrays(arrays["imd_features"])}
        self._dense[record_id] = arrays
        if len(self._dense) > DENSE_CACHE_RECORDS:
            self._dense.popitem(last=False)
        return arrays
