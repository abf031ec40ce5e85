"""Top-k search over a memory's global image embeddings: the shortlist that geometric retrieval scores.

A memory built from DROID-scale data holds 1e5-1e6 records; the semantic filter and IMD must not
visit them all on every query. An EmbeddingIndex holds one task's rows and returns the k rows whose
unit embeddings have the largest inner product with the target's:
- below EXACT_SEARCH_LIMIT rows, exactly (one matrix-vector product over the rows, in memory);
- above it, with a faiss IVF index over 8-bit scalar-quantised vectors (1 byte per dimension, so
  1e6 1280-d rows take 1.3 GB), whose RESCORE_FACTOR x k candidates are re-scored exactly from the
  embeddings themselves (read on demand, e.g. from a RowFile) before the top k are kept.
REFERENCE section 7: a flat numpy search is fine to 1e4 rows (<= 2 ms), 75-340 ms at 1e6.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ram_drake.perception.errors import PerceptionError

EXACT_SEARCH_LIMIT = 50_000  # rows; more: the approximate (IVF) index with exact re-scoring
# Approximate search: candidates re-scored exactly per row returned. On 18 queries of a 1e6-record
# memory 1.1 found as many of the exact top 500 as 2 (99.6%: what the IVF's probes reach; 1: 98.4%).
RESCORE_FACTOR = 1.1
IVF_TRAINING_ROWS_PER_LIST = 40  # k-means training sample per inverted list (faiss warns below 39)
IVF_PROBED_FRACTION = 1 / 32  # share of the inverted lists a query scans ...
IVF_MIN_PROBED = 8  # ... and at least this many
IVF_TRAINING_ITERATIONS = 10  # k-means iterations
ADD_BATCH_ROWS = 16_384  # rows read and added at a time while building

# rows(positions) -> (n, D) float32 embeddings of those memory rows (ascending positions).
RowReader = Callable[[np.ndarray], np.ndarray]


class RowFile:
    """A file of fixed-size float32 rows (N, D), written once in order and read row by row with
    pread: a query reads the few thousand rows it re-scores without mapping the file into memory.

    The file is raw little-endian float32, row-major, with no header; its size must be N * D * 4.
    """

    def __init__(self, path: str | os.PathLike, dimension: int):
        self.path = Path(path)
        self.dimension = dimension
        self.row_bytes = 4 * dimension
        size = self.path.stat().st_size
        if size % self.row_bytes:
            raise PerceptionError(
                f"{self.path} holds {size} bytes, not a whole number of {dimension}-float32 rows: "
                "it is damaged or was written with another dimension; delete it to rebuild it"
            )
        self.rows = size // self.row_bytes
        self._file = open(self.path, "rb")  # open while the RowFile is read; close() closes it

    @classmethod
    def write(cls, path: str | os.PathLike, batches, dimension: int) -> RowFile:
        """Write the (n, D) float32 batches one after the other (atomically: a temporary file renamed
        at the end), then open the file for reading."""
        path = Path(path)
        partial = path.with_name(path.name + ".partial")
        with open(partial, "wb") as file:
            for batch in batches:
                batch = np.ascontiguousarray(batch, dtype="<f4")
                if batch.ndim != 2 or batch.shape[1] != dimension:
                    raise PerceptionError(f"row batch is {batch.shape}, expected (n, {dimension})")
                file.write(batch.tobytes())
        os.replace(partial, path)
        return cls(path, dimension)

    def read(self, positions: np.ndarray) -> np.ndarray:
        """(n, D) float32 rows at positions (n,), in that order."""
        positions = np.asarray(positions, dtype=np.int64)
        if len(positions) and (positions.min() < 0 or positions.max() >= self.rows):
            raise PerceptionError(f"row positions must be in [0, {self.rows}) for {self.path}")
        out = np.empty((len(positions), self.dimension), dtype="<f4")
        view = memoryview(out).cast("B")  # each row read straight into its place
        descriptor, size, preadv = self._file.fileno(), self.row_bytes, os.preadv
        for i, offset in enumerate((positions * size).tolist()):
            preadv(descriptor, (view[i * size : (i + 1) * size],), offset)
        return out.astype(np.float32, copy=False)

    def close(self) -> None:
        self._file.close()


class EmbeddingIndex:
    """The top-k rows of one set of memory rows (e.g. one task's) by inner product with a query.

    positions: (N,) the memory rows indexed, ascending; rows: reads their unit embeddings. Exact below
    EXACT_SEARCH_LIMIT rows (the embeddings are kept, N x D float32), approximate above (faiss IVF,
    8-bit scalar quantiser, re-scored exactly through rows). build_s: seconds the build took.
    """

    def __init__(self, positions: np.ndarray, rows: RowReader, dimension: int, seed: int = 0):
        start = time.perf_counter()
        self.positions = np.asarray(positions, dtype=np.int64)
        self.rows = rows
        self.exact = len(self.positions) <= EXACT_SEARCH_LIMIT
        if self.exact:
            self.embeddings = rows(self.positions)
        else:
            self.faiss_index = build_ivf_index(self.positions, rows, dimension, seed)
        self.build_s = time.perf_counter() - start

    def __len__(self) -> int:
        return len(self.positions)

    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(memory positions (n,), similarities (n,), embeddings (n, D)) of the n = min(k, N) most
        similar rows (ties: the lower position first), in ascending position."""
        query = np.asarray(query, dtype=np.float32)
        k = min(k, len(self.positions))
        if self.exact:
            scores = self.embeddings @ query
            kept = np.sort(top_k(np.arange(len(self.positions)), scores, k)[0])
            return self.positions[kept], scores[kept], self.embeddings[kept]
        lists = self.faiss_index.nlist
        self.faiss_index.nprobe = min(lists, max(IVF_MIN_PROBED, round(lists * IVF_PROBED_FRACTION)))
        rescored = min(math.ceil(RESCORE_FACTOR * k), len(self.positions))
        _, found = self.faiss_index.search(query[None], rescored)
        candidates = np.sort(self.positions[found[0][found[0] >= 0]])
        rows = self.rows(candidates)
        scores = rows @ query
        kept = np.sort(top_k(np.arange(len(candidates)), scores, k)[0])
        return candidates[kept], scores[kept], rows[kept]


def top_k(positions: np.ndarray, scores: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k highest scores and their positions, highest first (ties: the lower position first)."""
    if k < len(scores):
        kept = np.argpartition(-scores, k - 1)[:k]
        positions, scores = positions[kept], scores[kept]
    order = np.lexsort((positions, -scores))
    return positions[order], scores[order]


def build_ivf_index(positions: np.ndarray, rows: RowReader, dimension: int, seed: int):
    """A trained faiss IndexIVFScalarQuantizer (inner product, 8 bits) holding the rows at positions,
    with index ids 0..N-1 in their order. About sqrt(N) inverted lists, trained on a random sample
    of IVF_TRAINING_ROWS_PER_LIST rows per list; rows are added ADD_BATCH_ROWS at a time."""
    import faiss

    count = len(positions)
    lists = max(1, int(np.sqrt(count)))
    quantizer = faiss.IndexFlatIP(dimension)
    index = faiss.IndexIVFScalarQuantizer(
        quantizer, dimension, lists, faiss.ScalarQuantizer.QT_8bit, faiss.METRIC_INNER_PRODUCT
    )
    rng = np.random.default_rng(seed)
    sample = np.sort(rng.choice(count, min(count, IVF_TRAINING_ROWS_PER_LIST * lists), replace=False))
    index.cp.seed = seed
    index.cp.niter = IVF_TRAINING_ITERATIONS
    index.parallel_mode = 1  # one query's probed lists scanned in parallel (mode 0: queries only)
    index.train(rows(positions[sample]))
    for start in range(0, count, ADD_BATCH_ROWS):
        index.add(rows(positions[start : start + ADD_BATCH_ROWS]))
    return index
