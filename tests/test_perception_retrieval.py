"""Hierarchical retrieval: instruction parsing, task retrieval, semantic filter rule, IMD, ablations."""

import functools

import numpy as np
import pytest
import torch

from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.memory_features import (
    CONTEXT_RADIUS_PX,
    CONTEXT_SAMPLES,
    FEATURES_VERSION,
    IMD_DERIVED_NAMES,
    IMD_FACTOR_RANK,
    IMD_FACTORS,
    IMD_GRID,
    IMD_NAMES,
    IMD_NARROW,
    MemoryFeatures,
    compute_record_features,
    ensure_memory_features,
    feature_namespace,
    imd_level_factors,
    imd_representatives,
)
from ram_drake.perception.retrieval import (
    RetrievalConfig,
    estimated_instance_matching_distances,
    instance_matching_distance,
    instance_matching_distances,
    parse_instruction,
    retrieve,
    retrieve_tasks,
    semantic_filter,
    silhouette_iou,
)
from ram_drake.perception.synthetic import build_synthetic_memory, draw_synthetic_object
from tests.doubles.perception import PatchBackend, default_backend

WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="session")
def default():
    return default_backend()


@pytest.fixture(scope="module")
def memory_store(tmp_path_factory):
    store = MemoryStore.open(tmp_path_factory.mktemp("memory") / "store", create=True)
    build_synthetic_memory(store, 9, WIDTH, HEIGHT, seed=3)
    return store


@pytest.mark.parametrize(
    ("instruction", "task", "name"),
    [
        ("please open the drawer to find utensils", "open the drawer", "drawer"),
        ("Open the microwave.", "open the microwave", "microwave"),
        ("could you pick up the mug from the table", "pick up the mug from the table", "mug"),
        ("Robot, close the cabinet door, then go home", "close the cabinet door", "cabinet door"),
    ],
)
def test_parse_instruction(instruction, task, name):
    parsed = parse_instruction(instruction)
    assert (parsed.task, parsed.object_name) == (task, name)


def test_parse_instruction_prefers_the_memory_object_names_and_rejects_empty_text():
    assert parse_instruction("open the top drawer", ["drawer", "cabinet"]).object_name == "drawer"
    for empty in ("", "   ", ", ,"):
        with pytest.raises(PerceptionError, match="empty"):
            parse_instruction(empty)


def test_task_retrieval_exact_cross_task_and_unknown(default):
    tasks = ["open the cabinet", "open the drawer", "pick up the mug"]
    config = RetrievalConfig()
    matched, cross = retrieve_tasks(default, tasks, "open the drawer", config)
    assert not cross and [t for t, _ in matched] == ["open the drawer"]
    matched, cross = retrieve_tasks(default, tasks, "open the cupboard", config)
    assert cross and matched[0][0] == "open the cabinet"
    # The cross-task ablation skips the exact task even when it is present.
    matched, cross = retrieve_tasks(default, tasks, "open the drawer", RetrievalConfig(cross_task=True))
    assert cross and "open the drawer" not in [t for t, _ in matched]
    with pytest.raises(PerceptionError, match="no task in memory resembles"):
        retrieve_tasks(default, tasks, "sing a song about the weather", config)


def test_semantic_filter_follows_the_authors_rule():
    embeddings = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.8, 0.6], [0.0, 1.0]])
    scores = np.array([0.9, 0.8, 0.7, 0.05, 0.6])
    # 0 kept; 1 duplicates 0 (similarity 1 >= 0.8); 2 kept; 4 duplicates 2; 3 is below the threshold.
    assert semantic_filter(scores, embeddings, 0.1, 0.8, 30) == [0, 2]
    assert semantic_filter(scores, embeddings, 0.01, 0.8, 30) == [0, 2, 3]
    assert semantic_filter(scores, embeddings, 0.01, 0.8, 2) == [0, 2]
    assert semantic_filter(np.array([0.0]), embeddings[:1], 0.5, 0.8, 30) == [0]  # item 0 always stays


def test_imd_and_silhouette_known_answers():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(50, 8)).astype(np.float32)
    assert instance_matching_distance(target[:20], target) == pytest.approx(0.0, abs=1e-3)
    shifted = target[:20] + np.array([0.3] + [0.0] * 7, dtype=np.float32)
    assert instance_matching_distance(shifted, target) <= 0.3 + 1e-4
    # The distance to the nearest target, from the products, is the directly computed one.
    sources = [rng.normal(size=(30, 8)).astype(np.float16) for _ in range(3)]
    direct = [np.linalg.norm(s[:, None] - target[None], axis=2).min(1).mean() for s in sources]
    np.testing.assert_allclose(instance_matching_distances(sources, target), direct, rtol=1e-5)
    # bf16 products: identical features still at distance 0, others within bf16 rounding.
    assert instance_matching_distance(target[:20], target, bfloat16=True) == pytest.approx(0.0, abs=1e-6)
    exact, rounded = (instance_matching_distance(shifted, target, b) for b in (False, True))
    assert rounded == pytest.approx(exact, rel=0.05)
    a, b = np.zeros((4, 4)), np.zeros((4, 4))
    a[:2], b[:, :2] = 1, 1
    assert silhouette_iou(a, a) == 1.0 and silhouette_iou(a, b) == pytest.approx(4 / 12)
    np.testing.assert_allclose(silhouette_iou(np.stack([a, b, 0 * a]), a), [1.0, 4 / 12, 0.0])
    assert silhouette_iou(0 * a, 0 * a) == 0.0


def test_imd_with_products_on_the_maps_pixels_is_the_imd_with_hypercolumns(default, memory_store):
    records = memory_store.records()
    target = default.encode(memory_store.load_image(records[0])).dense(memory_store.load_mask(records[0]), 32)
    target_features = target.features.reshape(-1, 1752)[target.cell_mask.reshape(-1)]
    sources = []
    for record in records[1:5]:
        grid = default.encode(memory_store.load_image(record)).dense(memory_store.load_mask(record), 32)
        sources.append(grid.features.reshape(-1, 1752)[grid.cell_mask.reshape(-1)][:256].astype(np.float16))
    exhaustive = instance_matching_distances(sources, target_features)
    on_pixels = instance_matching_distances(
        sources, target_features, target_products=target.masked_cell_products()
    )
    np.testing.assert_allclose(on_pixels, exhaustive, rtol=1e-5)
    # Without the target features: their squared norms come from the products.
    products_only = instance_matching_distances(sources, None, target_products=target.masked_cell_products())
    np.testing.assert_allclose(products_only, exhaustive, rtol=1e-5)
    # The samples' squared norms given (the pack's) instead of computed: the same IMD; and they are
    # what the distances use (norms 0.5 too large: each squared distance 0.5 larger).
    norms = [(s.astype(np.float32) ** 2).sum(1) for s in sources]
    given_norms = instance_matching_distances(
        sources, None, target_products=target.masked_cell_products(), source_squared_norms=norms
    )
    np.testing.assert_allclose(given_norms, exhaustive, rtol=1e-5)
    nearest = [
        np.linalg.norm(s.astype(np.float32)[:, None] - target_features[None], axis=2).min(1) for s in sources
    ]
    larger_norms = [n + 0.5 for n in norms]
    larger = instance_matching_distances(
        sources, None, target_products=target.masked_cell_products(), source_squared_norms=larger_norms
    )
    np.testing.assert_allclose(larger, [np.sqrt(d**2 + 0.5).mean() for d in nearest], rtol=1e-4)
    # The coarse stage's estimate with every sample its own representative is the IMD; with
    # imd_representatives, the weighted IMD of those, within a few percent of the IMD.
    products = target.masked_cell_products()
    everyone = [(np.arange(len(s)), np.full(len(s), 1 / len(s), np.float32)) for s in sources]
    estimated = estimated_instance_matching_distances(sources, everyone, products)
    np.testing.assert_allclose(estimated, exhaustive, rtol=1e-5)
    estimated = estimated_instance_matching_distances(sources, everyone, products, norms)
    np.testing.assert_allclose(estimated, exhaustive, rtol=1e-5)
    estimated = estimated_instance_matching_distances(sources, everyone, products, larger_norms)
    np.testing.assert_allclose(estimated, larger, rtol=1e-5)
    representatives = [imd_representatives(source) for source in sources]
    estimated = estimated_instance_matching_distances(sources, representatives, products)
    for source, (indices, weights), imd in zip(sources, representatives, estimated, strict=True):
        per_sample = [instance_matching_distance(source[[i]], target_features) for i in indices]
        assert imd == pytest.approx(float(np.dot(weights, per_sample)), rel=1e-5)
    np.testing.assert_allclose(estimated, exhaustive, rtol=0.1)
    rows = [source[indices] for source, (indices, _) in zip(sources, representatives, strict=True)]
    given_rows = estimated_instance_matching_distances(
        sources, representatives, products, representative_samples=rows
    )
    np.testing.assert_array_equal(given_rows, estimated)  # the rows given are the rows gathered
    wrong_rows = [np.zeros_like(r) for r in rows]  # ... and are the ones measured
    assert not np.allclose(
        estimated_instance_matching_distances(
            sources, representatives, products, representative_samples=wrong_rows
        ),
        estimated,
    )
    with pytest.raises(PerceptionError, match="needs the target features"):
        instance_matching_distances(
            sources, None, bfloat16=True, target_products=target.masked_cell_products()
        )


def test_wide_levels_are_packed_factored_and_give_the_same_imd(default, memory_store):
    """The default backend's 320- and 1280-channel levels: the pack keeps their samples as
    coefficients x basis (rank ~40 of 256 samples), whose products are the samples' to within their
    float16 rounding, so IMD with them is the IMD; a level of full rank is not factored. The narrow
    levels' columns come from the pack's contiguous copy, the same values as the samples'."""
    assert default.level_channels() == (40, 112, 320, 1280)
    ensure_memory_features(memory_store, default, progress=None)
    memory = MemoryFeatures(memory_store, default)
    records = memory_store.records()
    target = default.encode(memory_store.load_image(records[0])).dense(memory_store.load_mask(records[0]), 32)
    products = target.masked_cell_products()
    sources, factors, narrow = [], [], []
    for record in records[1:5]:
        arrays = memory.dense(record.record_id, IMD_NAMES)
        samples = arrays["imd_features"]
        assert set(arrays[IMD_FACTORS]) == {2, 3}
        np.testing.assert_array_equal(arrays[IMD_NARROW][0], samples[:, :40])
        np.testing.assert_array_equal(arrays[IMD_NARROW][1], samples[:, 40:152])
        narrow.append(arrays[IMD_NARROW])
        for level, (coefficients, basis) in arrays[IMD_FACTORS].items():
            start = sum(default.level_channels()[:level])
            block = samples[:, start : start + basis.shape[1]].astype(np.float32)
            assert basis.shape[0] <= IMD_FACTOR_RANK < len(samples) and coefficients.shape == (
                len(samples),
                basis.shape[0],
            )
            np.testing.assert_allclose(
                coefficients.astype(np.float32) @ basis.astype(np.float32), block, atol=3e-3
            )
        sources.append(samples)
        factors.append(arrays[IMD_FACTORS])
    as_tensors = {
        level: tuple(torch.from_numpy(a).float() for a in pair) for level, pair in factors[0].items()
    }
    np.testing.assert_allclose(  # a factored level's squared norm is its coefficients'
        products.products_and_norms(sources[0], factors=as_tensors)[1].numpy(),
        (sources[0].astype(np.float32) ** 2).sum(1),
        rtol=2e-3,
    )
    direct = instance_matching_distances(sources, None, target_products=products)
    factored = instance_matching_distances(sources, None, target_products=products, source_factors=factors)
    np.testing.assert_allclose(factored, direct, rtol=1e-3)
    norms = [memory.dense(r.record_id, IMD_DERIVED_NAMES)["imd_squared_norms"] for r in records[1:5]]
    with_norms = instance_matching_distances(
        sources, None, target_products=products, source_factors=factors, source_squared_norms=norms
    )
    np.testing.assert_allclose(with_norms, direct, rtol=1e-3)
    with_columns = instance_matching_distances(
        sources,
        None,
        target_products=products,
        source_factors=factors,
        source_squared_norms=norms,
        source_columns=narrow,
    )
    np.testing.assert_array_equal(with_columns, with_norms)
    columns_norms_computed = instance_matching_distances(
        sources, None, target_products=products, source_factors=factors, source_columns=narrow
    )
    np.testing.assert_array_equal(columns_norms_computed, factored)
    with pytest.raises(PerceptionError, match="columns of level 0"):
        products(sources[0], columns={0: np.zeros((256, 39), np.float16)})
    assert imd_level_factors(np.random.default_rng(0).normal(size=(256, 300)), (300,)) == {}  # rank 256
    wrong = {3: (torch.zeros(256, 4), torch.zeros(4, 320))}
    with pytest.raises(PerceptionError, match="factors of level 3"):
        products(torch.from_numpy(sources[0]).float(), factors=wrong)


def test_imd_representatives_stand_for_all_samples_in_proportion():
    rng = np.random.default_rng(4)
    clusters = rng.normal(size=(4, 64)) * 3
    sizes = [100, 80, 50, 26]
    samples = np.concatenate(
        [c + 0.1 * rng.normal(size=(n, 64)) for c, n in zip(clusters, sizes, strict=True)]
    )
    indices, weights = imd_representatives(samples.astype(np.float16), count=4)
    assert indices.dtype == np.int16 and weights.dtype == np.float32
    # One representative in each cluster, weighted by its size: the k-means clusters are found.
    found = sorted(zip(np.searchsorted(np.cumsum(sizes), indices, side="right"), weights, strict=True))
    assert [cluster for cluster, _ in found] == [0, 1, 2, 3]
    np.testing.assert_allclose([w for _, w in found], np.array(sizes) / sum(sizes))
    again = imd_representatives(samples.astype(np.float16), count=4)
    np.testing.assert_array_equal(again[0], indices)  # the same every time
    # Fewer samples than representatives: every sample, equally weighted, the rest unused.
    indices, weights = imd_representatives(samples[:3], count=4)
    np.testing.assert_array_equal(indices[:3], [0, 1, 2])
    np.testing.assert_allclose(weights, [1 / 3, 1 / 3, 1 / 3, 0], rtol=1e-6)


def query(backend, store, index, instruction, config):
    ensure_memory_features(store, backend, progress=None)
    memory = MemoryFeatures(store, backend)
    record = store.records()[index]
    encoded = backend.encode(store.load_image(record))
    mask = store.load_mask(record)
    return retrieve(
        backend,
        memory,
        instruction,
        backend.embed_encoded(encoded, mask),
        encoded.dense(mask, IMD_GRID),
        config,
    ), record


# The identical record's IMD is the rounding of the fp16 cache and of its levels' factors in the
# pack (fp32 products; near 0 a distance is the square root of those ~1e-4 errors), or at most a
# bf16 near-tie.
IDENTICAL_IMD = {False: 0.02, True: 0.05}


@pytest.mark.parametrize("bfloat16", [False, True])
@pytest.mark.parametrize("index", [0, 4, 8])
def test_a_record_identical_to_the_target_has_the_lowest_imd(memory_store, index, bfloat16):
    backend = PatchBackend()
    config = RetrievalConfig(
        use_task_retrieval=False, use_semantic_filter=False, silhouette_weight=0.0, imd_bfloat16=bfloat16
    )
    result, record = query(backend, memory_store, index, "open the drawer", config)
    assert result.best.record_id == record.record_id
    assert result.geometric[0][1] < IDENTICAL_IMD[bfloat16]
    assert result.geometric[1][1] > 0.1
    assert len(result.geometric) == len(memory_store)


@pytest.mark.parametrize("bfloat16", [False, True])
def test_with_the_default_backend_the_identical_record_has_the_lowest_imd(memory_store, default, bfloat16):
    config = RetrievalConfig(
        use_task_retrieval=False, use_semantic_filter=False, silhouette_weight=0.0, imd_bfloat16=bfloat16
    )
    result, record = query(default, memory_store, 5, "open the microwave", config)
    assert result.best.record_id == record.record_id
    assert result.geometric[0][1] < IDENTICAL_IMD[bfloat16]
    assert min(row[1] for row in result.geometric[1:]) > 0.1


def test_stages_narrow_the_candidates_and_can_be_switched_off(memory_store, default):
    result, record = query(default, memory_store, 1, "please open the cabinet", RetrievalConfig())
    assert result.matched_tasks[0][0] == "open the cabinet" and not result.cross_task
    cabinets = [r.record_id for r in memory_store.records() if r.task == "open the cabinet"]
    assert result.task_candidates == cabinets
    assert set(result.semantic_candidates) <= set(cabinets) and result.semantic_candidates
    assert result.best.record_id == record.record_id  # the target is in memory: IMD 0, IoU 1
    assert set(result.semantic_scores) == set(cabinets)

    everything = RetrievalConfig(
        use_task_retrieval=False, use_semantic_filter=False, use_geometric_retrieval=False
    )
    result, _ = query(default, memory_store, 1, "open the cabinet", everything)
    assert result.task_candidates == [r.record_id for r in memory_store.records()]
    assert result.semantic_candidates == result.task_candidates and result.geometric == []
    assert result.best.record_id == result.task_candidates[0]

    result, _ = query(default, memory_store, 1, "open the cupboard", RetrievalConfig())
    assert result.cross_task and result.matched_tasks[0][0] == "open the cabinet"


def test_feature_cache_built_by_worker_processes_is_the_serial_one(tmp_path):
    store = MemoryStore.open(tmp_path / "store", create=True)
    build_synthetic_memory(store, 9, WIDTH, HEIGHT, seed=3)
    backend = PatchBackend(patch=3)
    factory = functools.partial(PatchBackend, patch=3)
    assert ensure_memory_features(store, backend, None, workers=2, backend_factory=factory, batch_size=2) == 9
    memory = MemoryFeatures(store, backend)
    for position, record in enumerate(store.records()):
        serial = compute_record_features(backend, record, store.load_image(record), store.load_mask(record))
        np.testing.assert_array_equal(memory.global_embeddings[position], serial["global"])
        np.testing.assert_array_equal(memory.dense(record.record_id)["imd_features"], serial["imd_features"])
    with pytest.raises(PerceptionError, match="backend_factory"):
        ensure_memory_features(store, PatchBackend(patch=7), None, workers=2)


def test_memory_features_are_cached_once_per_backend_settings(tmp_path):
    # Its own store: the record appended below must not change the module's store for other tests.
    memory_store = MemoryStore.open(tmp_path / "store", create=True)
    build_synthetic_memory(memory_store, 9, WIDTH, HEIGHT, seed=3)
    backend = PatchBackend()
    ensure_memory_features(memory_store, backend, progress=None)
    assert ensure_memory_features(memory_store, backend, progress=None) == 0  # nothing left to encode
    other = PatchBackend(patch=3)
    assert other.settings_key != backend.settings_key
    progress = []
    encoded = ensure_memory_features(
        memory_store, other, progress=lambda done, total: progress.append((done, total)), batch_size=4
    )
    assert encoded == 9
    assert progress == [(4, 9), (8, 9), (9, 9)]  # after each batch
    # Interrupted after its feature files were written but before its index: resumed, nothing encoded.
    (memory_store.root / "features" / feature_namespace(other) / "index-global.npz").unlink()
    assert ensure_memory_features(memory_store, other, progress=None) == 0
    assert MemoryFeatures(memory_store, other).global_embeddings.shape[0] == 9
    item = draw_synthetic_object("drawer", 99, WIDTH, HEIGHT)
    memory_store.append(
        task=item.task,
        object_name="drawer",
        source="custom",
        waypoints=item.waypoints,
        image=item.image,
        mask=item.mask,
    )
    assert ensure_memory_features(memory_store, backend, progress=None) == 1
    memory = MemoryFeatures(memory_store, backend)
    cached = memory.dense(memory_store.records()[-1].record_id)
    assert cached["imd_features"].dtype == np.float16 and cached["imd_features"].shape[0] <= 256
    assert cached["waypoint_features"].shape[0] == len(item.waypoints)
    assert memory.global_embeddings.shape[0] == len(memory_store)
    # The context around the contact: the contact first, then mask pixels near it, with features.
    context = cached["context_uv"]
    np.testing.assert_allclose(context[0], np.round(item.waypoints[0]))
    assert 8 < len(context) <= CONTEXT_SAMPLES and cached["context_features"].shape[0] == len(context)
    assert np.all(np.linalg.norm(context - context[0], axis=1) <= CONTEXT_RADIUS_PX)
    u, v = context[1:].astype(int).T
    assert item.mask[v, u].all()


def test_a_cache_from_an_older_feature_format_is_computed_again(tmp_path):
    memory_store = MemoryStore.open(tmp_path / "store", create=True)
    build_synthetic_memory(memory_store, 2, WIDTH, HEIGHT, seed=3)
    backend = PatchBackend()
    ensure_memory_features(memory_store, backend, progress=None)
    assert feature_namespace(backend) == f"{backend.settings_key}-{FEATURES_VERSION}"
    # Features cached under the bare settings key (before the context features) are not read.
    record = memory_store.records()[0]
    assert memory_store.read_features(backend.settings_key, record.record_id) is None
    assert set(MemoryFeatures(memory_store, backend).dense(record.record_id)) >= {
        "context_uv",
        "context_features",
    }


def test_an_empty_memory_is_a_typed_error(tmp_path):
    store = MemoryStore.open(tmp_path / "empty", create=True)
    backend = PatchBackend()
    assert ensure_memory_features(store, backend, progress=None) == 0
    encoded = backend.encode(draw_synthetic_object("drawer", 0, WIDTH, HEIGHT).image)
    memory = MemoryFeatures(store, backend)
    with pytest.raises(PerceptionError, match="holds no records"):
        retrieve(
            backend,
            memory,
            "open the drawer",
            backend.embed_encoded(encoded, None),
            encoded.dense(None, IMD_GRID),
        )


def test_querying_without_caches_is_a_typed_error(memory_store):
    with pytest.raises(PerceptionError, match="ensure_memory_features"):
        MemoryFeatures(memory_store, PatchBackend(patch=7))
