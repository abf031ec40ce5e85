"""The benchmark's baselines and ablations as perception settings, on a synthetic memory (no simulator)."""

from dataclasses import replace

import numpy as np
import pytest

from ram_drake.evaluation.baselines import ABLATIONS, ROBO_ABC_RETRIEVAL, RandomAffordance
from ram_drake.evaluation.benchmark import (
    BenchmarkError,
    ablation_method,
    ablation_names,
    methods_from_names,
    with_memory_fraction,
)
from ram_drake.evaluation.executors import PerceptionSpec
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.lifting import LiftingConfig
from ram_drake.perception.memory_features import IMD_GRID, MemoryFeatures, ensure_memory_features
from ram_drake.perception.retrieval import RetrievalConfig, memory_subset, retrieve
from ram_drake.perception.synthetic import build_synthetic_memory, draw_synthetic_object, synthetic_intrinsics
from tests.doubles.perception import PatchBackend

WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="module")
def memory(tmp_path_factory):
    """12 records, 4 of each of open the drawer / cabinet / microwave, with PatchBackend features."""
    store = MemoryStore.open(tmp_path_factory.mktemp("memory") / "store", create=True)
    build_synthetic_memory(store, 12, WIDTH, HEIGHT, seed=5)
    backend = PatchBackend()
    ensure_memory_features(store, backend, progress=None)
    return store, backend, MemoryFeatures(store, backend)


def query(memory, config: RetrievalConfig, instruction="open the drawer", seed=99):
    store, backend, features = memory
    target = draw_synthetic_object("drawer", seed, WIDTH, HEIGHT)
    encoded = backend.encode(target.image)
    embedding = backend.embed_encoded(encoded, target.mask)
    return retrieve(backend, features, instruction, embedding, encoded.dense(target.mask, IMD_GRID), config)


def tasks_of(store, ids):
    return {store.get(record_id).task for record_id in ids}


def test_memory_subsets_are_per_task_nested_and_reproducible(memory):
    store = memory[0]
    records = store.records()
    half, quarter = memory_subset(records, 0.5), memory_subset(records, 0.25)
    per_task = {task: [records[i] for i in half if records[i].task == task] for task in store.tasks()}
    assert {task: len(kept) for task, kept in per_task.items()} == {task: 2 for task in store.tasks()}
    assert len(quarter) == 3 and set(quarter) <= set(half)  # ceil(0.25 * 4) = 1 per task, inside 0.5's
    assert memory_subset(list(reversed(records)), 0.5) == sorted(len(records) - 1 - i for i in half)
    assert len(memory_subset(records, 0.01)) == 3  # every task keeps a record
    assert memory_subset(records, 1.0) == list(range(len(records)))
    with pytest.raises(PerceptionError, match="memory_fraction"):
        RetrievalConfig(memory_fraction=0.0)


def test_each_ablation_switch_changes_what_retrieval_considers(memory):
    store = memory[0]
    drawers = {r.record_id for r in store.records() if r.task == "open the drawer"}
    full = query(memory, RetrievalConfig())
    assert set(full.task_candidates) == drawers and full.geometric and not full.cross_task

    fraction = query(memory, RetrievalConfig(memory_fraction=0.5))
    kept = {store.records()[i].record_id for i in memory_subset(store.records(), 0.5)}
    assert set(fraction.task_candidates) == drawers & kept and len(fraction.task_candidates) == 2

    no_task = query(memory, RetrievalConfig(**ABLATIONS["no-task-retrieval"]))
    assert len(no_task.task_candidates) == 12 and tasks_of(store, no_task.task_candidates) == set(
        store.tasks()
    )

    cross = query(memory, RetrievalConfig(**ABLATIONS["cross-task"]))
    assert cross.cross_task and not set(cross.task_candidates) & drawers  # its own records withheld

    # PatchBackend's image-text score is constant: the filter keeps what de-duplication keeps.
    no_filter = query(memory, RetrievalConfig(**ABLATIONS["no-semantic-filter"]))
    assert no_filter.semantic_candidates == no_filter.task_candidates
    assert {row[0] for row in no_filter.geometric} == drawers

    no_geometry = query(memory, RetrievalConfig(**ABLATIONS["no-geometric-retrieval"]))
    assert no_geometry.geometric == [] and no_geometry.ranked_ids == no_geometry.semantic_candidates


def test_robo_abc_ranks_the_whole_memory_by_image_similarity_alone(memory):
    store, backend, features = memory
    result = query(memory, RetrievalConfig(**ROBO_ABC_RETRIEVAL), instruction="open the microwave")
    target = draw_synthetic_object("drawer", 99, WIDTH, HEIGHT)
    similarity = features.global_embeddings @ backend.embed_encoded(backend.encode(target.image), target.mask)
    ids = [record.record_id for record in store.records()]
    assert result.ranked_ids == [ids[i] for i in np.argsort(-similarity, kind="stable")]  # all 12, by cosine
    assert result.geometric == [] and result.matched_tasks == []
    assert result.semantic_scores[ids[0]] == pytest.approx(float(similarity[0]))  # no image-text term


def test_methods_and_ablations_are_named_settings_of_one_spec():
    spec = PerceptionSpec("/memory")
    ram, roboabc, random, oracle = methods_from_names(["ram", "roboabc", "random", "oracle"], spec)
    assert ram.perception == spec and random.perception is None and oracle.perception is None
    assert dict(roboabc.perception.retrieval_options) == ROBO_ABC_RETRIEVAL
    assert dict(roboabc.perception.transfer_options)["candidate_records"] == 1
    assert ablation_method("full", spec) == ram
    cross = ablation_method("cross-task", spec)
    assert cross.name == "ram:cross-task" and dict(cross.perception.retrieval_options) == {"cross_task": True}
    clip = ablation_method("backend-clip", spec)
    assert clip.perception.backend == "clip" and clip.optional
    half = ablation_method("memory-0.5", spec)
    assert half.name == "ram:memory-0.5" and dict(half.perception.retrieval_options) == {
        "memory_fraction": 0.5
    }
    assert with_memory_fraction(roboabc, 0.5).name == "roboabc:memory-0.5"
    assert with_memory_fraction(random, 0.5) == random  # no memory to cut
    names = ablation_names("default")
    assert "backend-default" not in names and "backend-dift" in names and "memory-0.1" in names
    for bad in ("memory-2", "memory-x", "no-lifting"):
        with pytest.raises(BenchmarkError):
            ablation_method(bad, spec)
    with pytest.raises(BenchmarkError, match="needs a memory"):
        methods_from_names(["roboabc"], None)
    with pytest.raises(BenchmarkError, match="unknown method 'vrb'"):
        methods_from_names(["vrb"], spec)


def synthetic_scene(seed: int):
    item = draw_synthetic_object("cabinet", seed, WIDTH, HEIGHT)
    return item, item.depth(), synthetic_intrinsics(WIDTH, HEIGHT)


UP_C = np.array([0.0, -1.0, 0.0])  # the synthetic camera looks level: up is -y


def test_random_contacts_lie_on_the_mask_with_a_lifting_candidate_and_repeat_with_their_seed():
    item, depth, intrinsics = synthetic_scene(3)
    results = [
        RandomAffordance(seed)(item.image, depth, intrinsics, "", item.mask, UP_C) for seed in range(6)
    ]
    for result in results:
        u, v = result.affordance_2d.contact_uv.astype(int)
        assert item.mask[v, u] and result.record is None and result.retrieval is None
        lifted = result.affordance_3d
        assert any(np.allclose(lifted.direction_C, c) for c in lifted.candidates_C)
        assert lifted.direction_C @ UP_C >= -np.sin(np.deg2rad(30.0)) - 1e-9  # never into the support
        assert np.linalg.norm(result.affordance_2d.direction_uv) == pytest.approx(1.0)
    again = RandomAffordance(2)(item.image, depth, intrinsics, "", item.mask, UP_C)
    np.testing.assert_array_equal(again.affordance_2d.contact_uv, results[2].affordance_2d.contact_uv)
    np.testing.assert_array_equal(again.affordance_3d.direction_C, results[2].affordance_3d.direction_C)
    assert len({tuple(r.affordance_2d.contact_uv) for r in results}) == 6
    assert len({tuple(np.round(r.affordance_3d.direction_C, 6)) for r in results}) > 1


def test_random_takes_any_candidate_where_lifting_can_use_none():
    """Limits no direction meets (a push drawn on a face that looks up gives that in the suite): the
    episode still gets a direction among the candidates, not a crash of the whole benchmark."""
    item, depth, intrinsics = synthetic_scene(3)
    nothing_usable = LiftingConfig(max_descent_deg=-90.0, max_ascent_deg=-90.0)
    result = RandomAffordance(0, nothing_usable)(item.image, depth, intrinsics, "", item.mask, UP_C)
    lifted = result.affordance_3d
    assert not lifted.usable.any()
    assert any(np.allclose(lifted.direction_C, c) for c in lifted.candidates_C)


def test_random_needs_depth_on_the_mask():
    item, depth, intrinsics = synthetic_scene(3)
    with pytest.raises(PerceptionError, match="needs depth"):
        RandomAffordance(0)(item.image, None, intrinsics, "", item.mask)
    with pytest.raises(PerceptionError, match="no pixel with valid depth"):
        RandomAffordance(0)(item.image, np.where(item.mask, 0.0, depth), intrinsics, "", item.mask, UP_C)


def test_a_spec_builds_ram_perception_with_its_settings(memory):
    store, backend, _ = memory
    spec = replace(
        methods_from_names(["roboabc"], PerceptionSpec(str(store.root)))[0].perception,
        retrieval_options=(("memory_fraction", 0.5), *dict(ROBO_ABC_RETRIEVAL).items()),
    )
    perception = spec.build(backend=backend)
    assert perception.retrieval_config.memory_fraction == 0.5
    assert not perception.retrieval_config.use_task_retrieval
    assert perception.transfer_config.candidate_records == 1
    # Another method's spec over the same memory and backend shares the loaded stack.
    ram = PerceptionSpec(str(store.root)).configured(perception)
    assert ram.memory is perception.memory and ram.backend is perception.backend
    assert ram.retrieval_config == RetrievalConfig() and perception.retrieval_config.memory_fraction == 0.5


def test_a_random_episode_has_no_retrieval_stage_to_fail():
    from ram_drake.evaluation.diagnostics import first_failed_stage
    from tests.doubles.diagnostics import executed, perceived_stages

    def perception(contact_on_part):
        return perceived_stages(retrieved=False, dtm_ok=contact_on_part, c3d_ok=contact_on_part)

    execution = executed()
    assert first_failed_stage(False, perception(False), execution) == "transfer"
    assert first_failed_stage(False, perception(True), execution) == "motion"
