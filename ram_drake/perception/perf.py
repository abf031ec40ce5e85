"""`ram-drake perf perception`: per-stage timings of RAM perception on a synthetic memory.

Up to base_records (default SCALED_ABOVE) records the memory is a store of synthetic images
(perception.synthetic), its features cached by the backend; above it, a ScaledMemory of that many
rows made from a store of base_records images: global embeddings for every row (a RowFile on disk),
dense maps of the base records read only for a query's shortlist.

The view (VIEWS): "object-centric" times what the robot runs, RamPerceptionSystem's
perceive_object_centric on the whole camera image (the object's crop, 384 pixels on its longer side,
the crop included in the time) against records cut as `ram-drake collect` cuts them; "full-frame"
perceives the whole width x height image against whole-image records.
"""

from __future__ import annotations

import functools
import os
import resource
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ram_drake.perception.synthetic import (
    KINDS,
    build_synthetic_memory,
    draw_synthetic_object,
    synthetic_intrinsics,
)

STAGE_NAMES = (
    "encode",
    "task_retrieval",
    "shortlist",
    "semantic_filter",
    "geometric_retrieval",
    "transfer",
    "lifting",
)
SCALED_ABOVE = 660  # records; a larger memory is scaled from a store of this many images
VIEWS = ("object-centric", "full-frame")


# Instruction sets that change what perception costs (bf16 products, the encoder's and faiss's kernels).
CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")


def cpu_description(cpuinfo: str | None = None) -> dict:
    """The CPU the figures come from, read off Linux's /proc/cpuinfo (or the text given): its model
    name, family and model number, the cores this process may use, and which of CPU_FLAGS it has.
    Timings from different CPUs do not compare: the machine behind a session can change. {"cores": n}
    alone where /proc/cpuinfo cannot be read."""
    affinity = getattr(os, "sched_getaffinity", None)  # Linux; elsewhere the machine's count
    description = {"cores": len(affinity(0)) if affinity else os.cpu_count() or 1}
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as file:
                cpuinfo = file.read(200_000)
        except OSError:
            return description
    fields = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the first processor's block describes them all
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    flags = set(fields.get("flags", "").split())
    return description | {
        "model_name": fields.get("model name", "unknown"),
        "family": fields.get("cpu family", "unknown"),
        "model": fields.get("model", "unknown"),
        "flags": [flag for flag in CPU_FLAGS if flag in flags],
    }


def cpu_line(cpu: dict) -> str:
    """A cpu_description as one line, e.g. "AMD EPYC (family 26, model 2), 2 cores, avx2 avx512f"."""
    named = ""
    if "model_name" in cpu:
        named = f"{cpu['model_name']} (family {cpu['family']}, model {cpu['model']}), "
    flags = " ".join(cpu.get("flags", [])) or f"none of {' '.join(CPU_FLAGS)}"
    return f"{named}{cpu['cores']} cores, {flags}"


def peak_resident_mb() -> float:
    """This process's peak resident memory (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_perception_perf(
    records: int = 660,
    backend_name: str = "default",
    queries: int = 5,
    width: int = 640,
    height: int = 480,
    backend=None,
    seed: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
    backend_options: dict | None = None,
    threads: int | None = None,
    cache_workers: int = 1,
    memory_dir: str | Path | None = None,
    base_records: int = SCALED_ABOVE,
    view: str = "object-centric",
    check_exact: bool = False,
) -> dict:
    """Build a synthetic memory of `records` records, cache its features, run `queries` queries on
    new synthetic views and report median stage times (ms), each query's retrieval and total ms,
    and per query the model loads and feature extractions (a warm system does 0 and 1), the peak
    resident memory, the setup times (the shortlist indexes' build included) and the CPU
    (cpu_description).

    progress(what, done, total): the long steps (caching the features, generating a scaled memory's
    embeddings, the queries) as they go; None: silent.
    backend: an already loaded backend (else make_backend(backend_name, **backend_options)).
    threads: torch's thread count, set once before anything runs (None: torch's default).
    cache_workers: processes caching the memory's features. memory_dir: where the memory is built
    and kept for the next run (None: a temporary directory, removed at the end). base_records: the
    most records built as images; a larger memory is scaled from that many. view: one of VIEWS
    (module docstring). check_exact: also perceive each query again, untimed, with exact IMD for
    every candidate on the cached samples (imd_refined=0, imd_factors=False) and report under
    "exact_imd_agreement" in how many queries the best record, the transferred record and the
    affordance (2D and 3D contact and direction) are the same."""
    import torch

    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.memory_features import (
        MemoryFeatures,
        ensure_memory_features,
    )
    from ram_drake.perception.pipeline import RamPerception, perceive_object_centric
    from ram_drake.perception.retrieval import RetrievalConfig
    from ram_drake.perception.scaled_memory import ScaledMemory

    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}: use one of {VIEWS}")
    object_centric = view == "object-centric"
    if threads is not None:
        torch.set_num_threads(threads)

    def counter(label: str):
        return None if progress is None else functools.partial(progress, label)

    images = min(records, base_records)
    with tempfile.TemporaryDirectory(prefix="ram-drake-perf-") as scratch:
        root = Path(memory_dir or scratch)
        start = time.perf_counter()
        name = f"synthetic-{images}-{width}x{height}-seed{seed}" + ("-crops" if object_centric else "")
        store = MemoryStore.open(root / name, create=True)
        if len(store) < images:  # a memory_dir keeps what an earlier run built
            build_synthetic_memory(
                store, images, width, height, seed, first=len(store), object_centric=object_centric
            )
        build_s = time.perf_counter() - start

        start = time.perf_counter()
        backend = backend or make_backend(backend_name, **(backend_options or {}))
        load_s = time.perf_counter() - start
        start = time.perf_counter()
        factory = functools.partial(make_backend, backend_name, **(backend_options or {}))
        ensure_memory_features(store, backend, counter("caching memory features"), cache_workers, factory)
        memory = MemoryFeatures(store, backend)
        cache_s = time.perf_counter() - start
        start = time.perf_counter()
        if records > images:
            memory = ScaledMemory(
                memory, records, root, seed=seed, progress=counter("generating global embeddings")
            )
        scale_s = time.perf_counter() - start
        perception = RamPerception(store, backend, seed=seed, memory=memory)
        start = time.perf_counter()
        for task in memory.tasks:
            memory.task_index(task)
        index_s = time.perf_counter() - start

        intrinsics = synthetic_intrinsics(width, height)

        def perceive(with_perception, target, instruction):
            if object_centric:
                return perceive_object_centric(
                    with_perception, target.image, target.depth(), intrinsics, instruction, target.mask
                )[1]
            return with_perception(target.image, target.depth(), intrinsics, instruction, target.mask)

        exact = None
        if check_exact:
            exact_config = RetrievalConfig(imd_refined=0, imd_factors=False)
            exact = RamPerception(store, backend, retrieval=exact_config, seed=seed, memory=memory)
        kinds = tuple(KINDS)
        stage_rows, totals, loads, extractions, retrieved, agreement = [], [], [], [], [], []
        for index in range(queries):
            kind = kinds[index % len(kinds)]
            target = draw_synthetic_object(kind, 10_000_019 + seed * 7919 + index, width, height)
            loads_before, extractions_before = backend.load_counts()
            instruction = f"please {KINDS[kind]}"
            start = time.perf_counter()
            result = perceive(perception, target, instruction)
            totals.append(1e3 * (time.perf_counter() - start))
            loads_after, extractions_after = backend.load_counts()
            loads.append(loads_after - loads_before)
            extractions.append(extractions_after - extractions_before)
            stages = dict(result.stage_ms)
            stages.pop("retrieval")
            stages.update(result.retrieval.stage_ms)
            stage_rows.append(stages)
            retrieved.append(result.retrieval.ranked_ids[0])
            if exact is not None:
                agreement.append(same_answers(result, perceive(exact, target, instruction)))
            if progress is not None:
                progress("queries", index + 1, queries)
    stage_ms = {name: float(np.median([row[name] for row in stage_rows])) for name in STAGE_NAMES}
    retrieval_stages = ("task_retrieval", "shortlist", "semantic_filter", "geometric_retrieval")
    retrieval_ms = [sum(row[name] for name in retrieval_stages) for row in stage_rows]
    report = {
        "records": records,
        "image_size": [width, height],
        "view": view,
        "backend": backend.name,
        "backend_settings_key": backend.settings_key,
        "queries": queries,
        "threads": torch.get_num_threads(),
        "cpu": cpu_description(),
        "stage_ms": stage_ms,
        "retrieval_ms": float(np.median(retrieval_ms)),
        "total_ms": float(np.median(totals)),
        "retrieval_ms_per_query": retrieval_ms,
        "total_ms_per_query": totals,
        "model_loads_per_query": float(np.mean(loads)),
        "feature_extractions_per_query": float(np.mean(extractions)),
        "peak_resident_mb": peak_resident_mb(),
        "retrieved": retrieved,
        "setup_s": {
            "memory_build": build_s,
            "backend_load": load_s,
            "feature_cache": cache_s,
            "scaled_embeddings": scale_s,
            "index_build": index_s,
        },
    }
    if check_exact:
        report["exact_imd_agreement"] = {"queries": queries} | {
            name: sum(row[name] for row in agreement) for name in ANSWERS
        }
    return report


ANSWERS = ("best_record", "transferred_record", "affordance")


def same_answers(result, exact) -> dict[str, bool]:
    """Whether two PerceptionResults of one view give the same ANSWERS."""
    affordances = [
        np.concatenate(
            [
                r.affordance_2d.contact_uv,
                r.affordance_2d.direction_uv,
                r.affordance_3d.contact_C,
                r.affordance_3d.direction_C,
            ]
        )
        for r in (result, exact)
    ]
    return {
        "best_record": result.retrieval.ranked_ids[0] == exact.retrieval.ranked_ids[0],
        "transferred_record": result.record.record_id == exact.record.record_id,
        "affordance": bool(np.allclose(*affordances, atol=1e-6)),
    }
