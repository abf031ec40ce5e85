"""The shortlist before geometric retrieval: EmbeddingIndex (exact and IVF), RowFile, ScaledMemory,
and retrieval with a shortlist picking what exhaustive IMD picks."""

import numpy as np
import pytest

import ram_drake.perception.index as index_module
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.index import EmbeddingIndex, RowFile, top_k
from ram_drake.perception.memory_features import (
    FEATURE_NAMES,
    IMD_DERIVED_NAMES,
    IMD_FACTORS,
    IMD_GRID,
    IMD_NAMES,
    IMD_NARROW,
    IMD_PACK_ARRAYS,
    MemoryFeatures,
    RowIds,
    ensure_memory_features,
    imd_representatives,
)
from ram_drake.perception.retrieval import RetrievalConfig, retrieve
from ram_drake.perception.scaled_memory import ScaledMemory
from ram_drake.perception.synthetic import build_synthetic_memory
from tests.doubles.perception import PatchBackend

WIDTH, HEIGHT = 160, 120


def clustered_embeddings(rows: int, dimension: int = 32, clusters: int = 20, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(clusters, dimension))
    embeddings = centres[rng.integers(clusters, size=rows)] + 0.3 * rng.normal(size=(rows, dimension))
    return (embeddings / np.linalg.norm(embeddings, axis=1, keepdims=True)).astype(np.float32)


def test_top_k_orders_by_score_then_position():
    positions, scores = top_k(np.array([5, 3, 9, 1]), np.array([0.2, 0.9, 0.9, 0.5], np.float32), 3)
    assert positions.tolist() == [3, 9, 1] and scores.tolist() == pytest.approx([0.9, 0.9, 0.5])


@pytest.mark.parametrize("approximate", [False, True])
def test_embedding_index_finds_the_exact_top_k(monkeypatch, approximate):
    embeddings = clustered_embeddings(4000)
    if approximate:  # the faiss IVF index, re-scored exactly
        monkeypatch.setattr(index_module, "EXACT_SEARCH_LIMIT", 100)
    positions = np.arange(0, 8000, 2)  # the index holds every other memory row
    index = EmbeddingIndex(positions, lambda p: embeddings[p // 2], embeddings.shape[1])
    assert index.exact is not approximate and len(index) == 4000 and index.build_s >= 0
    for query in embeddings[:40:4]:
        found, similarity, rows = index.search(query, 10)
        expected = np.sort(np.argsort(-(embeddings @ query), kind="stable")[:10])  # by position
        assert found.tolist() == (2 * expected).tolist()
        np.testing.assert_allclose(similarity, embeddings[expected] @ query, rtol=1e-6)
        np.testing.assert_array_equal(rows, embeddings[expected])


def test_row_file_reads_rows_back_and_rejects_a_damaged_file(tmp_path):
    rows = clustered_embeddings(100, dimension=8)
    row_file = RowFile.write(tmp_path / "rows.f32", [rows[:60], rows[60:]], 8)
    assert row_file.rows == 100
    np.testing.assert_array_equal(row_file.read(np.array([99, 0, 42])), rows[[99, 0, 42]])
    with pytest.raises(PerceptionError, match="positions"):
        row_file.read(np.array([100]))
    row_file.close()
    with open(tmp_path / "rows.f32", "ab") as file:
        file.write(b"\0\0")
    with pytest.raises(PerceptionError, match="damaged"):
        RowFile(tmp_path / "rows.f32", 8)


@pytest.fixture(scope="module")
def patch_memory(tmp_path_factory):
    """24 records, 8 of each of open the drawer / cabinet / microwave, with PatchBackend features."""
    store = MemoryStore.open(tmp_path_factory.mktemp("memory") / "store", create=True)
    build_synthetic_memory(store, 24, WIDTH, HEIGHT, seed=11)
    backend = PatchBackend()
    ensure_memory_features(store, backend, progress=None)
    return store, backend


def retrieve_own_view(store, backend, memory, record, config):
    """Retrieval for a query that is the record's own image and mask."""
    encoded = backend.encode(store.load_image(record))
    mask = store.load_mask(record)
    embedding = backend.embed_encoded(encoded, mask)
    result = retrieve(
        backend, memory, f"please {record.task}", embedding, encoded.dense(mask, IMD_GRID), config
    )
    return result


@pytest.mark.parametrize("approximate", [False, True])
def test_retrieval_with_a_shortlist_picks_the_record_exhaustive_imd_picks(
    monkeypatch, patch_memory, approximate
):
    """Every record's own view is a query whose nearest record is known (itself): a shortlist of 3
    of a task's 8 records keeps it, and IMD over the shortlist picks it as IMD over all records does."""
    store, backend = patch_memory
    if approximate:
        monkeypatch.setattr(index_module, "EXACT_SEARCH_LIMIT", 2)
    memory = MemoryFeatures(store, backend)
    exhaustive = RetrievalConfig(use_semantic_filter=False)  # IMD on every record of the task
    shortlisted = RetrievalConfig(shortlist_size=3)
    for record in store.records():
        everything = retrieve_own_view(store, backend, memory, record, exhaustive)
        assert len(everything.geometric) == 8 and everything.best.record_id == record.record_id
        short = retrieve_own_view(store, backend, memory, record, shortlisted)
        assert len(short.semantic_scores) == 3 and len(short.task_candidates) == 8
        assert short.best.record_id == everything.best.record_id
    assert all(index.exact is not approximate for index in memory._indexes.values())


def test_coarse_to_fine_imd_picks_the_record_exact_imd_picks(patch_memory):
    """With more candidates than imd_refined, IMD estimated from each candidate's representative
    samples chooses which get the exact IMD: every record's own view still retrieves itself, the
    refined rows come first with the exact IMDs, and the others follow."""
    store, backend = patch_memory
    memory = MemoryFeatures(store, backend)
    exact = RetrievalConfig(use_semantic_filter=False, imd_refined=0)
    coarse = RetrievalConfig(use_semantic_filter=False, imd_refined=2)
    for record in store.records():
        everything = retrieve_own_view(store, backend, memory, record, exact)
        assert everything.refined == 8
        fine = retrieve_own_view(store, backend, memory, record, coarse)
        assert fine.best.record_id == everything.best.record_id == record.record_id
        assert fine.refined == 2 and len(fine.geometric) == 8
        exact_imd = {row[0]: row[1] for row in everything.geometric}
        for record_id, imd, _, _ in fine.geometric[:2]:
            assert imd == pytest.approx(exact_imd[record_id], rel=1e-6)
        assert fine.geometric[0][3] <= fine.geometric[1][3]
    with pytest.raises(PerceptionError, match="imd_refined must be >= 0"):
        RetrievalConfig(imd_refined=-1)


def test_memory_fraction_applies_to_each_task_rows(patch_memory):
    store, backend = patch_memory
    memory = MemoryFeatures(store, backend)
    half = {task: memory.task_rows(task, 0.5) for task in memory.tasks}
    assert all(len(rows) == 4 for rows in half.values())
    for task, rows in half.items():
        assert set(rows) <= set(memory.task_rows(task)) and set(memory.task_rows(task, 0.25)) <= set(rows)
    record = store.records()[0]
    result = retrieve_own_view(
        store, backend, memory, record, RetrievalConfig(memory_fraction=0.5, shortlist_size=2)
    )
    assert set(result.task_candidates) == set(memory.record_ids(half[record.task]))
    assert set(result.semantic_scores) <= set(result.task_candidates) and len(result.semantic_scores) == 2


def test_dense_arrays_are_read_as_asked_for_and_kept(patch_memory, monkeypatch):
    """Geometric retrieval's IMD arrays come from the memory-mapped pack, equal to the record's file
    (the representatives to what imd_representatives makes of it, their rows and the narrow levels'
    columns to the samples', the squared norms the samples'); transfer reads the rest from the file
    later, and nothing is read twice."""
    store, backend = patch_memory
    memory = MemoryFeatures(store, backend)
    asked = []
    read_features = store.read_features
    monkeypatch.setattr(store, "read_features", lambda *args: asked.append(args[2]) or read_features(*args))
    record_id = store.records()[5].record_id
    packed = memory.dense(record_id, IMD_NAMES)
    assert set(packed) == {*IMD_NAMES, *IMD_DERIVED_NAMES, IMD_FACTORS, IMD_NARROW} and asked == []
    assert packed[IMD_FACTORS] == {}  # the patch backend's one level is too narrow to factor
    everything = {*FEATURE_NAMES, *IMD_DERIVED_NAMES, IMD_FACTORS, IMD_NARROW}
    assert set(memory.dense(record_id)) == everything
    assert set(memory.dense(record_id, IMD_NAMES)) == everything  # kept: nothing read
    assert asked == [[name for name in FEATURE_NAMES if name not in IMD_NAMES]]
    from_file = read_features(memory.namespace, record_id, IMD_NAMES)
    for name in IMD_NAMES:
        assert packed[name].dtype == from_file[name].dtype
        np.testing.assert_array_equal(packed[name], from_file[name])
    indices, weights = imd_representatives(from_file["imd_features"])
    np.testing.assert_array_equal(packed["imd_representatives"], indices)
    np.testing.assert_array_equal(packed["imd_weights"], weights)
    np.testing.assert_array_equal(packed["imd_representative_samples"], from_file["imd_features"][indices])
    assert list(packed[IMD_NARROW]) == [0]  # the one level, all its columns
    np.testing.assert_array_equal(packed[IMD_NARROW][0], from_file["imd_features"])
    samples = from_file["imd_features"].astype(np.float32)
    np.testing.assert_allclose(packed["imd_squared_norms"], (samples**2).sum(1), rtol=1e-6)


def test_the_imd_pack_follows_the_records_and_is_rebuilt_when_damaged(tmp_path):
    store = MemoryStore.open(tmp_path / "store", create=True)
    build_synthetic_memory(store, 6, WIDTH, HEIGHT, seed=3)
    backend = PatchBackend()
    ensure_memory_features(store, backend, progress=None)
    namespace = MemoryFeatures(store, backend).namespace
    build_synthetic_memory(store, 8, WIDTH, HEIGHT, seed=3, first=6)  # two more records
    assert len(store.read_pack(namespace, "imd")[0]) == 6
    ensure_memory_features(store, backend, progress=None)
    ids, arrays = store.read_pack(namespace, "imd")
    assert ids == [r.record_id for r in store.records()]
    memory = MemoryFeatures(store, backend)
    for record_id in (ids[0], ids[-1]):
        from_file = store.read_features(namespace, record_id, IMD_NAMES)
        np.testing.assert_array_equal(
            memory.dense(record_id, IMD_NAMES)["imd_features"], from_file["imd_features"]
        )
    packed = (tmp_path / "store" / "features" / namespace).glob("pack-imd-*.npy")
    assert len(list(packed)) == len(IMD_PACK_ARRAYS) + 1  # one generation: and the narrow columns
    # A pack written before the representatives were packed is written again, with them.
    earlier_layout = {
        "features": (arrays["features"].shape[1:], np.float16),
        "count": ((), np.int32),
        "silhouette": ((IMD_GRID, IMD_GRID), np.uint8),
    }
    earlier_rows = [{name: arrays[name][k] for name in earlier_layout} for k in range(len(ids))]
    store.write_pack(namespace, "imd", ids, earlier_layout, earlier_rows)
    assert MemoryFeatures(store, backend)._pack is None
    ensure_memory_features(store, backend, progress=None)
    np.testing.assert_array_equal(store.read_pack(namespace, "imd")[1]["weights"], arrays["weights"])
    # A damaged array: the pack is unreadable, queries read the files, ensure writes it again.
    features = next((tmp_path / "store" / "features" / namespace).glob("pack-imd-*.features.npy"))
    features.write_bytes(b"\x93NUMPY garbage")
    assert MemoryFeatures(store, backend)._pack is None
    ensure_memory_features(store, backend, progress=None)
    assert MemoryFeatures(store, backend)._pack is not None and store.orphan_files() == []
    # A pack written before the narrow levels' columns were packed is written again, with them.
    ids, arrays = store.read_pack(namespace, "imd")
    without = {name: (a.shape[1:], a.dtype) for name, a in arrays.items() if name != "narrow_samples"}
    store.write_pack(
        namespace, "imd", ids, without, [{n: arrays[n][k] for n in without} for k in range(len(ids))]
    )
    assert MemoryFeatures(store, backend)._pack is None
    ensure_memory_features(store, backend, progress=None)
    np.testing.assert_array_equal(
        store.read_pack(namespace, "imd")[1]["narrow_samples"], arrays["narrow_samples"]
    )


def test_a_memory_that_cannot_be_written_is_queried_from_its_files(patch_memory, monkeypatch, caplog):
    store, backend = patch_memory
    namespace = MemoryFeatures(store, backend).namespace
    monkeypatch.setattr(store, "read_pack", lambda *args: None)  # as if it had no pack ...

    def read_only(*args):
        raise PermissionError(13, "Read-only file system")

    monkeypatch.setattr(store, "write_pack", read_only)  # ... and could not write one
    ensure_memory_features(store, backend, progress=None)
    assert "IMD pack not written" in caplog.text
    memory = MemoryFeatures(store, backend)
    record_id = store.records()[0].record_id
    np.testing.assert_array_equal(
        memory.dense(record_id, IMD_NAMES)["imd_features"],
        store.read_features(namespace, record_id, IMD_NAMES)["imd_features"],
    )


def test_scaled_memory_rows_are_variants_of_the_base_records(tmp_path, patch_memory):
    store, backend = patch_memory
    base = MemoryFeatures(store, backend)
    scaled = ScaledMemory(base, 1000, tmp_path, noise=0.3)
    assert len(scaled) == 1000 and scaled.tasks == base.tasks
    ids = scaled.record_ids(np.array([0, 25, 999]))
    assert ids[1] == f"{base.record_ids(np.array([1]))[0]}-x25"
    record = scaled.record(ids[1])
    assert record.record_id == ids[1] and record.task == store.records()[1].task
    np.testing.assert_array_equal(
        scaled.dense(ids[1])["imd_features"], base.dense(store.records()[1].record_id)["imd_features"]
    )
    rows = scaled.global_rows(np.array([1, 25]))
    np.testing.assert_allclose(np.linalg.norm(rows, axis=1), 1.0, rtol=1e-5)
    assert (rows @ base.global_embeddings[1]).min() > 0.9  # close to their base record's
    np.testing.assert_array_equal(scaled.semantic_keys(np.array([25])), base.semantic_key_rows[[1]])
    assert RowIds(scaled, [np.array([0, 999]), np.array([25])]) == ids  # merged in ascending order
    for wrong in ("nonsense", f"{base.record_ids(np.array([2]))[0]}-x25", f"{ids[0][:-3]}-x1000"):
        with pytest.raises(PerceptionError, match="not in this scaled memory"):
            scaled.record(wrong)
    again = ScaledMemory(base, 1000, tmp_path, noise=0.3)  # the row file is reused
    np.testing.assert_array_equal(again.global_rows(np.array([1, 25])), rows)
