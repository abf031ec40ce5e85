"""ScaledMemory: a memory of any size made from a small one's cached features.

For `ram-drake perf perception --records 1000000` (a DROID-scale memory holds 1e5-1e6 records) and
tests of retrieval at scale. Row i is a variant of the base memory's row i mod n: the same task,
object, image, waypoints and dense arrays (the base record's, read only when a query's shortlist
needs them), under its own record id ("<base id>-x<i>"), with a global embedding of its own: the
base's plus Gaussian noise of norm about `noise`, renormalised, so the variants of a base record
spread around it (cosine about 1 / sqrt(1 + noise^2)) as views of similar objects would. Only the
global embeddings are stored per row: N x D float32 in a RowFile (5.1 GB for 1e6 1280-d rows),
generated once in batches and read back by pread; the semantic vectors (and keys) are the base
records'.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from ram_drake.memory.record import AffordanceRecord
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.index import RowFile
from ram_drake.perception.memory_features import FEATURE_NAMES, MemoryFeatures, MemoryRows

GENERATE_BATCH_ROWS = 16_384


class ScaledMemory(MemoryRows):
    """`count` rows made from `base`'s (see the module docstring); the row file lives in directory
    (reused when it already holds these rows; progress(done, total) as rows are generated)."""

    def __init__(
        self,
        base: MemoryFeatures,
        count: int,
        directory: str | Path,
        noise: float = 0.5,
        seed: int = 0,
        progress: Callable[[int, int], None] | None = None,
    ):
        if count < len(base):
            raise PerceptionError(f"a scaled memory needs at least the base's {len(base)} rows, got {count}")
        self.base = base
        self.count = count
        self.noise = noise
        self.seed = seed
        self._base_ids = base.record_ids(np.arange(len(base)))
        self._base_positions = {record_id: i for i, record_id in enumerate(self._base_ids)}
        digest = hashlib.sha1(base.global_embeddings.tobytes()).hexdigest()[:12]
        path = Path(directory) / f"global-{count}-noise{noise:g}-seed{seed}-{digest}.f32"
        dimension = base.dimension
        if path.is_file() and path.stat().st_size == count * dimension * 4:
            self.row_file = RowFile(path, dimension)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.row_file = RowFile.write(path, self._generate(progress), dimension)
        codes = {task: i for i, task in enumerate(base.tasks)}
        base_codes = np.array([codes[base.record(i).task] for i in self._base_ids], dtype=np.int64)
        row_tasks = np.resize(base_codes, count)
        super().__init__(row_tasks, base.tasks, base.object_names, dimension)

    def _generate(self, progress: Callable[[int, int], None] | None) -> Iterator[np.ndarray]:
        rng = np.random.default_rng(self.seed)
        base = self.base.global_embeddings
        scale = np.float32(self.noise / np.sqrt(base.shape[1]))
        for start in range(0, self.count, GENERATE_BATCH_ROWS):
            stop = min(start + GENERATE_BATCH_ROWS, self.count)
            rows = base[np.arange(start, stop) % len(base)]
            rows = rows + scale * rng.standard_normal(rows.shape, dtype=np.float32)
            rows /= np.linalg.norm(rows, axis=1, keepdims=True)
            yield rows
            if progress is not None:
                progress(stop, self.count)

    def _base_row(self, record_id: str) -> int:
        """The base row of a record id of this memory (PerceptionError for another id)."""
        base_id, _, row = record_id.rpartition("-x")
        base_row = self._base_positions.get(base_id)
        if not row.isdigit() or int(row) >= self.count or base_row != int(row) % len(self._base_ids):
            raise PerceptionError(f"record {record_id!r} is not in this scaled memory of {self.count} rows")
        return base_row

    def record_ids(self, positions: np.ndarray) -> list[str]:
        n = len(self._base_ids)
        return [f"{self._base_ids[i % n]}-x{i}" for i in np.asarray(positions).tolist()]

    def global_rows(self, positions: np.ndarray) -> np.ndarray:
        return self.row_file.read(positions)

    def semantic_keys(self, positions: np.ndarray) -> np.ndarray:
        return self.base.semantic_key_rows[np.asarray(positions) % len(self._base_ids)]

    def record(self, record_id: str) -> AffordanceRecord:
        base_row = self._base_row(record_id)
        return dataclasses.replace(self.base.record(self._base_ids[base_row]), record_id=record_id)

    def dense(self, record_id: str, names: Sequence[str] = FEATURE_NAMES) -> dict[str, np.ndarray]:
        return self.base.dense(self._base_ids[self._base_row(record_id)], names)
