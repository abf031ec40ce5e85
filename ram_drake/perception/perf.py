"""`ram-drake perf perception`: per-stage timings of RAM perception on a synthetic memory."""

from __future__ import annotations

import sys
import tempfile
import time

import numpy as np

from ram_drake.perception.synthetic import (
    KINDS,
    build_synthetic_memory,
    draw_synthetic_object,
    synthetic_intrinsics,
)

STAGE_NAMES = ("encode", "task_retrieval", "semantic_filter", "geometric_retrieval", "transfer", "lifting")


def run_perception_perf(
    records: int = 660,
    backend_name: str = "default",
    queries: int = 5,
    width: int = 640,
    height: int = 480,
    backend=None,
    seed: int = 0,
    progress=None,
    backend_options: dict | None = None,
) -> dict:
    """Build a synthetic memory of `records` images in a temporary directory, cache its features,
    run `queries` queries on new synthetic views and report median stage times (ms) and, per query,
    the model loads and feature extractions (a warm system does 0 and 1).

    backend: an already loaded backend (else make_backend(backend_name, **backend_options))."""
    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.memory_features import stderr_progress
    from ram_drake.perception.pipeline import RamPerception

    progress = progress or stderr_progress
    with tempfile.TemporaryDirectory(prefix="ram-drake-perf-") as root:
        start = time.perf_counter()
        store = MemoryStore.open(f"{root}/memory", create=True)
        build_synthetic_memory(store, records, width, height, seed=seed)
        build_s = time.perf_counter() - start

        start = time.perf_counter()
        backend = backend or make_backend(backend_name, **(backend_options or {}))
        load_s = time.perf_counter() - start
        start = time.perf_counter()
        perception = RamPerception(store, backend, seed=seed, progress=progress)
        cache_s = time.perf_counter() - start

        intrinsics = synthetic_intrinsics(width, height)
        kinds = tuple(KINDS)
        stage_rows, totals, loads, extractions = [], [], [], []
        for index in range(queries):
            kind = kinds[index % len(kinds)]
            target = draw_synthetic_object(kind, 10_000_019 + seed * 7919 + index, width, height)
            loads_before, extractions_before = backend.load_counts()
            start = time.perf_counter()
            result = perception(
                target.image, target.depth(), intrinsics, f"please {KINDS[kind]}", target.mask
            )
            totals.append(1e3 * (time.perf_counter() - start))
            loads_after, extractions_after = backend.load_counts()
            loads.append(loads_after - loads_before)
            extractions.append(extractions_after - extractions_before)
            stages = dict(result.stage_ms)
            stages.pop("retrieval")
            stages.update(result.retrieval.stage_ms)
            stage_rows.append(stages)
            print(f"query {index + 1}/{queries}: {totals[-1]:.0f} ms", file=sys.stderr, flush=True)
    return {
        "records": records,
        "image_size": [width, height],
        "backend": backend.name,
        "backend_settings_key": backend.settings_key,
        "queries": queries,
        "stage_ms": {name: float(np.median([row[name] for row in stage_rows])) for name in STAGE_NAMES},
        "total_ms": float(np.median(totals)),
        "model_loads_per_query": float(np.mean(loads)),
        "feature_extractions_per_query": float(np.mean(extractions)),
        "setup_s": {"memory_build": build_s, "backend_load": load_s, "feature_cache": cache_s},
    }
