"""Hierarchical retrieval (RAM section 3.2): task retrieval -> semantic filtering -> geometric retrieval.

1. Task retrieval: the instruction's task phrase ("please open the drawer to find utensils" ->
   "open the drawer") is compared with the memory's task texts by text-embedding cosine. An exact task
   keeps its records; otherwise the most similar tasks above a floor are used (cross-task transfer).
2. Semantic filtering: first the task's records are cut to a shortlist, the
   RetrievalConfig.shortlist_size most similar to the target by global embedding (an
   EmbeddingIndex per task, perception.index: a 1e6-record memory costs a query what a 500-record
   one does; a smaller memory is not cut). Then score = cos(v(I_S), v(I_T)) * s(I_S, N), N the
   object name. As in the authors' code: sort descending, keep item 0, then keep an item only if
   its image similarity to the previously kept item is below 0.8 (de-duplication) and its score is
   above the threshold; at most 30 go on.
   Both bounds are calibrated per backend (FeatureBackend.semantic_threshold, .dedup_similarity).
3. Geometric retrieval: Instance Matching Distance IMD(S, T) = mean over source mask samples p of
   min_q ||F_S(p) - F_T(q)||_2 over the target's mask cells (one-directional), optionally combined with
   the silhouette overlap of the two masks (REFERENCE section 4: it does as well or better than IMD).
Each stage can be switched off for the paper's ablations, the memory cut to a fraction of each
task's records (the data-amount curve), and the semantic score reduced to the image similarity alone
(with the filter's bounds opened, Robo-ABC's retrieval: the memory ranked by image similarity).
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from ram_drake.instructions import instruction_words
from ram_drake.memory.object_names import object_name_from_task
from ram_drake.memory.record import AffordanceRecord, RecordError
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import DenseFeatures, FeatureBackend, HypercolumnProducts
from ram_drake.perception.memory_features import (
    IMD_DERIVED_NAMES,
    IMD_FACTORS,
    IMD_NAMES,
    IMD_NARROW,
    MemoryRows,
    RowIds,
    fraction_of_rows,
)

_POLITE_PREFIX = re.compile(r"^(please|can you|could you|would you|kindly|robot|now|go and|go)\b[\s,]*")
# A purpose or follow-up clause ends the task phrase: "open the drawer to find utensils".
_CLAUSE_BREAK = re.compile(r"\s(?:to|so that|so|in order to|and then|then|because|for me|please)\s.*$")


@dataclass(frozen=True)
class ParsedInstruction:
    task: str  # e.g. "open the drawer"
    object_name: str  # e.g. "drawer"


def parse_instruction(instruction: str, known_objects: Sequence[str] = ()) -> ParsedInstruction:
    """The task phrase and object name of a free-form instruction.

    known_objects: object names of the memory; the longest one that appears in the task phrase wins,
    else the object is read off the phrase (words after the verb and article, up to a preposition).
    """
    text = " ".join(instruction_words(instruction, commas=True))
    if not text.strip(" ,"):
        raise PerceptionError("the instruction is empty: say what to do, e.g. 'open the drawer'")
    while (match := _POLITE_PREFIX.match(text)) and match.end() > 0:
        text = text[match.end() :]
    text = text.split(",")[0].strip()
    task = _CLAUSE_BREAK.sub("", f" {text} ").strip() or text
    for name in sorted(known_objects, key=len, reverse=True):
        if re.search(rf"\b{re.escape(name.lower())}\b", task):
            return ParsedInstruction(task, name)
    try:
        return ParsedInstruction(task, object_name_from_task(task))
    except RecordError:
        known = f"; the memory's objects are {sorted(set(known_objects))}" if known_objects else ""
        raise PerceptionError(
            f"cannot find the object in instruction {instruction!r}: name it after the verb, "
            f"e.g. 'open the drawer'{known}"
        ) from None


@dataclass(frozen=True)
class RetrievalConfig:
    use_task_retrieval: bool = True
    use_semantic_filter: bool = True
    use_geometric_retrieval: bool = True
    cross_task: bool = False  # ablation: never use the instruction's own task, only similar ones
    exact_task_similarity: float = 0.95  # a memory task this similar counts as the same task
    task_similarity_floor: float = 0.5  # cross-task fallback: tasks at least this similar
    cross_task_margin: float = 0.05  # ... and within this of the most similar one
    semantic_threshold: float | None = None  # None: the backend's calibrated semantic_threshold
    dedup_similarity: float | None = None  # None: the backend's calibrated dedup_similarity
    max_candidates: int = 30
    # The semantic filter and IMD see only this many of the task's records, the most similar by
    # global embedding (an EmbeddingIndex per task): a 1e6-record memory costs a query what a
    # 500-record one does. A task with no more records is not cut.
    shortlist_size: int = 500
    # bf16 IMD products (instance_matching_distances): on the samples themselves, not the pack's
    # factors. On a 2-core AMD Zen 5 with avx512_bf16 (no AMX) geometric retrieval took 2-2.5x as
    # long as with the fp32 products on the factored levels; worth measuring only on a CPU with AMX.
    imd_bfloat16: bool = False
    # Coarse to fine: with more candidates than imd_refined, each one's IMD is first estimated from
    # its 16 representative samples (memory_features.imd_representatives; all candidates in one
    # product), and only the imd_refined best by that estimate get the exact IMD (ranked first).
    # 0: the exact IMD for all. On 60 synthetic 660-record validation queries the exact best was
    # 1st or 2nd by the estimate, the exact best 5 (transfer's candidates) within its best 8 in 59,
    # and the transferred affordance the one exact IMD for all gives in 60.
    imd_refined: int = 8
    # Exact IMD on the pack's factored levels (memory_features.imd_level_factors: the products to
    # within the cache's float16 rounding, at a third of the cost); False: with the samples.
    imd_factors: bool = True
    silhouette_weight: float = 1.0  # 0: IMD alone; cost = IMD / max IMD + w (1 - silhouette IoU)
    # Ablations beyond the stage switches: False scores records by cos(v_S, v_T) alone (no image-text
    # term); memory_fraction keeps that share of each task's records (memory_subset), 1.0 all.
    semantic_text_score: bool = True
    memory_fraction: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.memory_fraction <= 1.0:
            raise PerceptionError(f"memory_fraction must be in (0, 1], got {self.memory_fraction}")
        if self.shortlist_size < 1:
            raise PerceptionError(f"shortlist_size must be at least 1, got {self.shortlist_size}")
        if self.imd_refined < 0:
            raise PerceptionError(f"imd_refined must be >= 0 (0: exact IMD for all), got {self.imd_refined}")


@dataclass
class RetrievalResult:
    """Every stage's ranking, for inspection; best is the retrieved record."""

    instruction: ParsedInstruction
    matched_tasks: list[tuple[str, float]]  # (memory task, text similarity) used, best first
    cross_task: bool  # True when the instruction's task was not in memory (or the ablation forced it)
    task_candidates: Sequence[str]  # record ids after task retrieval (looked up as read: RowIds)
    semantic_scores: dict[str, float]  # record id -> cos(v_S, v_T) * s(I_S, N), shortlisted records
    semantic_candidates: list[str]  # record ids kept by the semantic filter, by score
    geometric: list[tuple[str, float, float, float]] = field(default_factory=list)  # (id, imd, iou, cost)
    # The first `refined` rows of geometric have exact IMDs; the rest (ranked after them) estimated
    # ones (RetrievalConfig.imd_refined).
    refined: int = 0
    best: AffordanceRecord | None = None
    # task_retrieval, shortlist, semantic_filter, geometric_retrieval
    stage_ms: dict[str, float] = field(default_factory=dict)

    @property
    def ranked_ids(self) -> Sequence[str]:
        """The final ranking (geometric if run, else semantic, else task order)."""
        if self.geometric:
            return [row[0] for row in self.geometric]
        return self.semantic_candidates or self.task_candidates


def retrieve_tasks(
    backend: FeatureBackend, memory_tasks: list[str], task: str, config: RetrievalConfig
) -> tuple[list[tuple[str, float]], bool]:
    """Memory tasks to use for a task phrase: ([(task, similarity)], cross_task)."""
    if not memory_tasks:
        raise PerceptionError("the memory holds no records: add demonstrations before querying it")
    query = backend.text_embedding(task)
    similarity = np.array([float(backend.text_embedding(t) @ query) for t in memory_tasks])
    order = np.argsort(-similarity)
    exact = [i for i in order if memory_tasks[i] == task or similarity[i] >= config.exact_task_similarity]
    if exact and not config.cross_task:
        return [(memory_tasks[exact[0]], float(similarity[exact[0]]))], False
    others = [i for i in order if i not in exact and similarity[i] >= config.task_similarity_floor]
    if not others:
        raise PerceptionError(
            f"no task in memory resembles {task!r} (text similarity >= {config.task_similarity_floor}); "
            f"memory tasks: {memory_tasks}"
        )
    best = similarity[others[0]]
    chosen = [i for i in others if similarity[i] >= best - config.cross_task_margin]
    return [(memory_tasks[i], float(similarity[i])) for i in chosen], True


def semantic_filter(
    scores: np.ndarray, embeddings: np.ndarray, threshold: float, dedup_similarity: float, max_candidates: int
) -> list[int]:
    """The authors' rule over candidates' scores (N,) and unit image embeddings (N, D): kept indices."""
    order = np.argsort(-scores, kind="stable")
    if len(order) == 0:
        return []
    kept = [int(order[0])]
    for index in order[1:]:
        if len(kept) >= max_candidates:
            break
        if embeddings[index] @ embeddings[kept[-1]] < dedup_similarity and scores[index] > threshold:
            kept.append(int(index))
    return kept


def instance_matching_distances(
    source_samples: Sequence[np.ndarray],
    target_features: np.ndarray | None,
    bfloat16: bool = False,
    target_products: HypercolumnProducts | None = None,
    source_factors: Sequence[dict[int, tuple[np.ndarray, np.ndarray]]] | None = None,
    source_squared_norms: Sequence[np.ndarray] | None = None,
    source_columns: Sequence[dict[int, np.ndarray]] | None = None,
) -> list[float]:
    """IMD of each candidate: mean over its samples (P, C) of the L2 distance to the nearest target
    feature (M, C).

    One product per sample and target finds each sample's nearest target: the largest
    m = s.t - |t|^2 / 2, as |s|^2 is the same for all targets, and its distance is
    sqrt(|s|^2 - 2 m). target_products: the target features' HypercolumnProducts (the same products
    on the feature maps' own pixels, several times faster for hypercolumns over a grid); None: one
    matrix multiply with target_features per candidate. target_features may be None with
    target_products (their squared norms come from it) unless bfloat16: the products in bf16 (without
    factors: RetrievalConfig.imd_bfloat16 says when that pays) then only pick the nearest target, whose
    distance is computed exactly in fp32 from target_features: the rounding (~1e-2 on the products)
    can only pick a near-tie neighbour, so an IMD can only grow by about that. source_factors: per
    candidate, its samples' level factors (memory_features.imd_level_factors, from the IMD pack)
    for target_products to use in those levels' products (fp32; the same to within the samples'
    float16 rounding, 1e-3 on the products, at a third of the multiply-adds). source_squared_norms:
    per candidate, its samples' squared norms (P,) (the pack's imd_squared_norms), not computed
    again with target_products (with factors: the samples' own, which the factors' product misses
    by the dropped singular values, each below 1e-3 of the largest). source_columns: per candidate,
    {level: (P, C_l)} its samples' columns of unfactored levels given apart (the pack's contiguous
    copy, memory_features.IMD_NARROW), read instead of the samples' own with target_products (for
    the products and, without source_squared_norms, the norms).
    """
    dtype = torch.bfloat16 if bfloat16 else torch.float32
    if target_features is None:
        if target_products is None or bfloat16:
            raise PerceptionError(
                "IMD needs the target features (for bf16 products or without target_products)"
            )
        half_target_squared = 0.5 * target_products.squared_norms[:, None]
    else:
        target = torch.from_numpy(np.asarray(target_features)).float()
        half_target_squared = 0.5 * (target * target).sum(1)[:, None]
    target_rounded = target.to(dtype) if target_products is None else None

    distances = []
    count = len(source_samples)
    for samples, factors, squared, columns in zip(
        source_samples,
        source_factors or [{}] * count,
        source_squared_norms or [None] * count,
        source_columns or [{}] * count,
        strict=True,
    ):
        if target_products is not None and not bfloat16:  # only the unfactored levels' columns read
            as_tensors = {
                level: (torch.from_numpy(coefficients).float(), torch.from_numpy(basis).float())
                for level, (coefficients, basis) in factors.items()
            }
            if squared is None:
                products, squared = target_products.products_and_norms(
                    np.asarray(samples), dtype, as_tensors, columns
                )
            else:
                products = target_products(np.asarray(samples), dtype, as_tensors, columns)
                squared = torch.from_numpy(np.asarray(squared, dtype=np.float32))
            distances.append(float(nearest_distances(squared, products.sub_(half_target_squared)).mean()))
            continue
        source = torch.from_numpy(np.asarray(samples)).float()
        if target_products is None:
            products = (target_rounded @ source.to(dtype).T).float()  # (M, P)
        else:
            products = target_products(source, dtype)
        products.sub_(half_target_squared)
        if bfloat16:
            nearest = products.argmax(dim=0)
            distances.append(float((source - target[nearest]).norm(dim=1).mean()))
        else:
            distances.append(
                float(nearest_distances(torch.linalg.vector_norm(source, dim=1).square_(), products).mean())
            )
    return distances


def nearest_distances(squared_norms: torch.Tensor, products: torch.Tensor) -> torch.Tensor:
    """(P,) each sample's distance to its nearest target, sqrt(|s|^2 - 2 max_t m), from the samples'
    squared norms (P,) and m = s.t - |t|^2 / 2 (M, P). amax: a twentieth of argmax's time over the
    (M, P) columns."""
    return (squared_norms - 2.0 * products.amax(dim=0)).clamp_min_(0.0).sqrt_()


def estimated_instance_matching_distances(
    source_samples: Sequence[np.ndarray],
    representatives: Sequence[tuple[np.ndarray, np.ndarray]],
    target_products: HypercolumnProducts,
    source_squared_norms: Sequence[np.ndarray] | None = None,
    representative_samples: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """Each candidate's IMD estimated from its representative samples: (indices, weights) per
    candidate (memory_features.imd_representatives), sum_j w_j d(s_j) with d a sample's distance to
    its nearest target feature; the representatives of all candidates in one product (fp32).
    source_squared_norms: per candidate, its samples' squared norms (P,), else computed.
    representative_samples: per candidate, the rows of its samples at its representatives' indices
    (the pack's contiguous copy), else gathered from source_samples."""

    def representative_rows(per_candidate: Sequence[np.ndarray]) -> np.ndarray:
        return np.concatenate(
            [np.asarray(a)[i] for a, (i, _) in zip(per_candidate, representatives, strict=True)]
        )

    if representative_samples is None:
        rows = representative_rows(source_samples)
    else:
        rows = np.concatenate([np.asarray(r) for r in representative_samples])
    if source_squared_norms is None:
        products, squared = target_products.products_and_norms(rows)
    else:
        products = target_products(rows)
        squared = torch.from_numpy(representative_rows(source_squared_norms).astype(np.float32, copy=False))
    products.sub_(0.5 * target_products.squared_norms[:, None])
    weighted = nearest_distances(squared, products).numpy() * np.concatenate([w for _, w in representatives])
    starts = np.cumsum([0] + [len(indices) for indices, _ in representatives[:-1]])
    return np.add.reduceat(weighted, starts)


def instance_matching_distance(
    source_samples: np.ndarray, target_features: np.ndarray, bfloat16: bool = False
) -> float:
    """IMD(S, T) of one candidate (see instance_matching_distances)."""
    return instance_matching_distances([source_samples], target_features, bfloat16)[0]


def silhouette_iou(a: np.ndarray, b: np.ndarray) -> float | np.ndarray:
    """Intersection over union of two box-normalised silhouettes (same grid shape (H, W)), or of
    each of a stack a (N, H, W) with b: (N,). No pixel in either: 0."""
    a, b = np.asarray(a) > 0.5, np.asarray(b) > 0.5
    union = np.logical_or(a, b).sum((-2, -1))
    iou = np.logical_and(a, b).sum((-2, -1)) / np.maximum(union, 1)
    return float(iou) if iou.ndim == 0 else iou


def memory_subset(records: Sequence[AffordanceRecord], fraction: float) -> list[int]:
    """Positions of the records kept when each task keeps ceil(fraction * its count) of its records
    (at least one; fraction_of_rows, the rule retrieval applies to each task's rows): those first in
    the order of a hash of their ids, so the subset is the same in every run and a smaller
    fraction's subset lies inside a larger one's."""
    by_task: dict[str, list[int]] = {}
    for position, record in enumerate(records):
        by_task.setdefault(record.task, []).append(position)
    kept = []
    for positions in by_task.values():
        ids = [records[i].record_id for i in positions]
        kept += [positions[i] for i in fraction_of_rows(ids, fraction)]
    return sorted(kept)


def retrieve(
    backend: FeatureBackend,
    memory: MemoryRows,
    instruction: str,
    target_embedding: np.ndarray,
    target_grid: DenseFeatures,
    config: RetrievalConfig = RetrievalConfig(),
) -> RetrievalResult:
    """Run the enabled stages for one target (its unit global embedding and 32x32 dense grid).

    After task retrieval the task's rows (memory_fraction of them) are cut to the
    config.shortlist_size most similar by global embedding (MemoryRows.shortlist, an EmbeddingIndex
    per task); the semantic filter and IMD see only those. A memory of no more rows is not cut.
    IMD runs coarse to fine (RetrievalConfig.imd_refined): of more candidates than that, only the best
    by an estimate from a subsample of their cells get the exact IMD.
    """
    clock = time.perf_counter()
    parsed = parse_instruction(instruction, memory.object_names)
    if config.use_task_retrieval:
        tasks, cross = retrieve_tasks(backend, memory.tasks, parsed.task, config)
        searched = [task for task, _ in tasks]
    else:
        tasks, cross, searched = [], False, memory.tasks
    task_candidates = RowIds(memory, [memory.task_rows(task, config.memory_fraction) for task in searched])
    if not len(task_candidates):
        raise PerceptionError("the memory holds no records: add demonstrations before querying it")
    result = RetrievalResult(parsed, tasks, cross, task_candidates, {}, [])
    result.stage_ms["task_retrieval"] = 1e3 * (time.perf_counter() - clock)
    clock = time.perf_counter()

    target_embedding = np.asarray(target_embedding, dtype=np.float32)
    positions, embeddings = memory.shortlist(
        searched, config.memory_fraction, target_embedding, config.shortlist_size
    )
    result.stage_ms["shortlist"] = 1e3 * (time.perf_counter() - clock)
    clock = time.perf_counter()

    ids = memory.record_ids(positions)
    image_similarity = embeddings @ target_embedding
    scores = image_similarity
    if config.semantic_text_score:
        scores = scores * backend.score_semantic_keys(memory.semantic_keys(positions), parsed.object_name)
    result.semantic_scores = {record_id: float(s) for record_id, s in zip(ids, scores, strict=True)}
    if config.use_semantic_filter:
        threshold = config.semantic_threshold
        if threshold is None:
            threshold = backend.semantic_threshold
        dedup = backend.dedup_similarity if config.dedup_similarity is None else config.dedup_similarity
        kept = semantic_filter(scores, embeddings, threshold, dedup, config.max_candidates)
    else:
        kept = list(range(len(positions)))
    result.semantic_candidates = [ids[k] for k in kept]
    result.stage_ms["semantic_filter"] = 1e3 * (time.perf_counter() - clock)
    clock = time.perf_counter()

    if config.use_geometric_retrieval:
        target_features = None  # products on the maps' pixels need only their norms, but for bf16
        if config.imd_bfloat16:
            target_features = target_grid.features[target_grid.cell_mask]
        names = (*IMD_NAMES, *IMD_DERIVED_NAMES)
        cached = [memory.dense(record_id, names) for record_id in result.semantic_candidates]
        samples = [c["imd_features"] for c in cached]
        squared_norms = [c["imd_squared_norms"] for c in cached]
        products = target_grid.masked_cell_products()
        ious = silhouette_iou(np.stack([c["silhouette"] for c in cached]), target_grid.cell_mask)

        def costs_of(imds: np.ndarray) -> np.ndarray:
            return imds / max(imds.max(), 1e-12) + config.silhouette_weight * (1.0 - ious)

        refined = np.arange(len(samples))
        if 0 < config.imd_refined < len(samples):
            representatives = [(c["imd_representatives"], c["imd_weights"]) for c in cached]
            representative_samples = [c["imd_representative_samples"] for c in cached]
            imds = estimated_instance_matching_distances(
                samples, representatives, products, squared_norms, representative_samples
            )
            refined = np.argsort(costs_of(imds), kind="stable")[: config.imd_refined]
        else:
            imds = np.zeros(len(samples))
        factors = [cached[i].get(IMD_FACTORS, {}) if config.imd_factors else {} for i in refined]
        imds[refined] = instance_matching_distances(
            [samples[i] for i in refined],
            target_features,
            config.imd_bfloat16,
            products,
            factors,
            [squared_norms[i] for i in refined],
            [cached[i].get(IMD_NARROW, {}) for i in refined],
        )
        costs = costs_of(imds)
        exact = np.zeros(len(samples), dtype=bool)
        exact[refined] = True
        order = np.lexsort((costs, ~exact))  # the exact ones first, each group by cost (stable)
        result.geometric = [
            (result.semantic_candidates[i], float(imds[i]), float(ious[i]), float(costs[i])) for i in order
        ]
        result.refined = len(refined)
    result.stage_ms["geometric_retrieval"] = 1e3 * (time.perf_counter() - clock)
    result.best = memory.record(result.ranked_ids[0])
    return result
