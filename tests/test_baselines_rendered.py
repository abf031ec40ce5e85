"""The baselines on rendered task scenes: valid affordances on the target, as RAM's system runs them."""

import numpy as np
import pytest

from ram_drake.evaluation.baselines import ROBO_ABC_RETRIEVAL, ROBO_ABC_TRANSFER, RandomAffordance
from ram_drake.evaluation.diagnostics import PerceivedAffordance, perception_diagnostics
from ram_drake.evaluation.perception_harness import render_scene
from ram_drake.geometry import invert_pose, object_crop, project_points, transform_points
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.pipeline import (
    OBJECT_CROP_MARGIN,
    OBJECT_CROP_SIZE,
    RamPerception,
    perceive_object_centric,
)
from ram_drake.perception.retrieval import RetrievalConfig
from ram_drake.perception.transfer import TransferConfig

pytestmark = pytest.mark.slow


def add_two_click_record(store, scene):
    """A custom record of a rendered memory-split scene: from the part's centre along its true motion."""
    truth = scene.truth
    crop = object_crop(scene.mask, OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE)
    part = truth.parts[0]
    p_W = part.X_WP[:3, 3]
    ends_W = np.stack([p_W, p_W + 0.1 * part.motion_at(p_W)])
    start, end = project_points(
        crop.intrinsics(truth.intrinsics), transform_points(invert_pose(truth.X_WC), ends_W)
    )
    return store.append(
        task=scene.task,
        object_name=truth.category,
        source="custom",
        waypoints=np.linspace(start, end, 6),
        image=crop.apply(truth.rgb),
        mask=crop.apply(scene.mask, nearest=True),
    )


@pytest.fixture(scope="module")
def memory(tmp_path_factory):
    from tests.doubles.perception import default_backend

    store = MemoryStore.open(tmp_path_factory.mktemp("memory") / "store", create=True)
    drawer = add_two_click_record(store, render_scene("open the drawer", 5, "memory"))
    add_two_click_record(store, render_scene("pickup the mug", 5, "memory"))
    return store, default_backend(), drawer


@pytest.fixture(scope="module")
def target():
    return render_scene("open the drawer", 0, "evaluation")


def perceive(perception, scene):
    truth = scene.truth
    crop, result = perceive_object_centric(
        perception, truth.rgb, truth.depth, truth.intrinsics, scene.task, scene.mask, truth.X_WC
    )
    diagnostics = perception_diagnostics(PerceivedAffordance.from_result(crop, result), truth)
    return crop, result, diagnostics


def check_valid(crop, result, scene):
    """The 2D contact on the object's mask, a unit direction, c3D on the object's depth."""
    mask = crop.apply(scene.mask, nearest=True)
    u, v = np.round(result.affordance_2d.contact_uv).astype(int)
    assert mask[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2].any()
    assert np.linalg.norm(result.affordance_3d.direction_C) == pytest.approx(1.0)
    depth = crop.apply(scene.truth.depth, nearest=True)
    cu, cv = result.affordance_3d.contact_uv.astype(int)
    assert mask[cv, cu] and result.affordance_3d.contact_C[2] == pytest.approx(depth[cv, cu], abs=1e-4)


def test_robo_abc_transfers_the_most_similar_image_s_contact_onto_the_object(memory, target):
    store, backend, drawer = memory
    perception = RamPerception(
        store,
        backend,
        retrieval=RetrievalConfig(**ROBO_ABC_RETRIEVAL),
        transfer=TransferConfig(**ROBO_ABC_TRANSFER),
        progress=None,
    )
    crop, result, diagnostics = perceive(perception, target)
    check_valid(crop, result, target)
    assert result.record.record_id == drawer.record_id  # the drawer looks more like a drawer than a mug
    assert result.retrieval.matched_tasks == [] and len(result.retrieval.ranked_ids) == 2
    assert diagnostics.retrieval.task_match and diagnostics.transfer.dtm_crop_px < 60.0


def test_random_draws_a_contact_on_the_object_and_a_lifting_candidate(target):
    perceived = [perceive(RandomAffordance(seed), target) for seed in (0, 1)]
    for crop, result, diagnostics in perceived:
        check_valid(crop, result, target)
        assert diagnostics.retrieval.record is None and diagnostics.retrieval.task_match is None
        assert 0.0 <= diagnostics.lifting.direction_error_deg <= 180.0
    again = perceive(RandomAffordance(1), target)[1]
    np.testing.assert_array_equal(again.affordance_3d.contact_C, perceived[1][1].affordance_3d.contact_C)
    assert not np.allclose(perceived[0][1].affordance_3d.contact_C, perceived[1][1].affordance_3d.contact_C)
