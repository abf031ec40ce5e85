"""One-shot visual imitation: the robot does what one demonstration shows, retrieval skipped.

Two demonstrations on the same chest of two drawers, seen in another pose (memory seed 10: the same
instance as seed 0, placed elsewhere), one clicking the top drawer's handle and one the bottom's,
must make the simulated Panda plan its grasp on the top and on the bottom drawer of seed 0's chest.
The episodes run only until the grasp is planned (the end of the perception posture, about 2.3 s).
"""

import numpy as np
import pytest

from ram_drake.evaluation.episode import run_task_episode
from ram_drake.memory.sources.extraction import SourceDataError
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.oneshot import OneShotPerception, add_demonstration_image, demonstration_store
from tests.doubles.demonstrations import PLANNED_BY_S, TARGET_SEED, TASK, drawer_demonstrations
from tests.doubles.perception import default_backend


@pytest.fixture(scope="module")
def demonstrations(tmp_path_factory):
    """{drawer joint: a one-record store of its two-click demonstration}."""
    image, mask, clicks = drawer_demonstrations()
    stores = {}
    for joint, (start, end) in clicks.items():
        store = MemoryStore.open(tmp_path_factory.mktemp("demo"), create=True)
        add_demonstration_image(store, image, TASK, start, end, mask)
        stores[joint] = store
    return stores


def planned_grasp(store, tmp_path):
    """Run the one-shot episode until its grasp is planned: (result, grasp TCP position in W)."""
    perception = OneShotPerception(store, store.records()[0].record_id, default_backend())
    plans = []

    def watch(t, run):
        if run.sequencer_status().plan is not None and not plans:
            plans.append(run.sequencer_status().plan)

    result = run_task_episode(
        TASK,
        TARGET_SEED,
        "memory",
        "oneshot",
        out_dir=tmp_path,
        time_limit=PLANNED_BY_S,
        perception=perception,
        observers=(watch,),
    )
    assert plans, result.simulation
    return result, np.asarray(plans[0].X_WG_grasp)[:3, 3]


@pytest.mark.slow
def test_two_demonstrations_on_one_chest_lead_to_grasps_on_their_own_drawers(demonstrations, tmp_path):
    grasps = {}
    for joint, store in demonstrations.items():
        result, p_WG = planned_grasp(store, tmp_path / joint)
        assert result.affordance == "oneshot"
        assert result.affordance_world.info["retrieved_record"] == store.records()[0].record_id
        diagnostics = result.diagnostics
        # The same diagnostics and panel as a RAM episode; the demonstration is the "retrieved" record.
        assert diagnostics.perception.retrieval.task_match
        assert diagnostics.perception.retrieval.object_match
        assert diagnostics.execution.grasp.found
        assert (tmp_path / joint / "perception.png").stat().st_size > 10_000
        assert diagnostics.perception.lifting.part == f"drawer::{joint}"
        grasps[joint] = p_WG
    # The top drawer's handle is 16 cm above the bottom one's; the grasps follow the demonstrations.
    assert grasps["drawer1_slide"][2] - grasps["drawer0_slide"][2] > 0.1


def test_a_demonstration_image_becomes_a_one_record_memory(tmp_path):
    from PIL import Image

    image = np.zeros((48, 64, 3), np.uint8)
    image[10:40, 10:50] = 200
    Image.fromarray(image).save(tmp_path / "demo.png")
    store, record_id = demonstration_store(
        TASK, str(tmp_path / "demo.png"), start_uv=(20, 20), end_uv=(30, 20), scratch=tmp_path / "m"
    )
    perception = OneShotPerception(store, record_id, default_backend())
    record = perception.demonstration
    assert (record.task, record.object_name, record.source) == (TASK, "drawer", "custom")
    assert np.allclose(record.waypoints[[0, -1]], [[20, 20], [30, 20]])
    # Whatever the view shows, the demonstration is the one record transferred from.
    retrieval = perception.retrieve_records("open the cabinet", np.zeros(4), None)
    assert retrieval.ranked_ids == [record.record_id] and retrieval.best is record


def test_one_shot_arguments_are_checked(tmp_path):
    store = MemoryStore.open(tmp_path / "m", create=True)
    with pytest.raises(PerceptionError, match="needs the memory"):
        demonstration_store(TASK, "000000-abc")
    with pytest.raises(PerceptionError, match="both its contact and its end"):
        demonstration_store(TASK, "demo.png", start_uv=(1, 1), scratch=tmp_path / "s")
    with pytest.raises(KeyError, match="no record '000000-abc'"):
        demonstration_store(TASK, "000000-abc", memory=store.root)
    with pytest.raises(FileNotFoundError, match="nowhere.png does not exist"):
        demonstration_store(TASK, "nowhere.png", start_uv=(1, 1), end_uv=(2, 2), scratch=tmp_path / "s")
    with pytest.raises(SourceDataError, match="same pixel"):
        add_demonstration_image(store, np.zeros((8, 8, 3), np.uint8), TASK, (2, 2), (2, 2))


@pytest.fixture
def cached_backend(monkeypatch):
    """`make_backend("default")` returns the session's backend (no reload inside cli.main)."""
    import ram_drake.perception.features as features

    backend = default_backend()
    monkeypatch.setattr(features, "make_backend", lambda name, **options: backend)


def test_transfer_from_a_demonstration_image_carries_its_clicks_by_the_view_shift(
    tmp_path, cached_backend, capsys
):
    import json

    from PIL import Image

    from ram_drake import cli
    from ram_drake.perception.synthetic import draw_synthetic_object

    demo = draw_synthetic_object("drawer", 7, 160, 120)
    shift = np.array([9, 6])  # the target view: the demonstration's image moved 9 px right, 6 px down
    target = np.roll(demo.image, tuple(shift[::-1]), axis=(0, 1))
    target_mask = np.roll(demo.mask, tuple(shift[::-1]), axis=(0, 1))
    Image.fromarray(demo.image).save(tmp_path / "demo.png")
    Image.fromarray(demo.mask.astype(np.uint8) * 255).save(tmp_path / "demo_mask.png")
    Image.fromarray(target).save(tmp_path / "rgb.png")
    Image.fromarray(target_mask.astype(np.uint8) * 255).save(tmp_path / "mask.png")
    pull = demo.waypoints[-1] - demo.waypoints[0]
    start = np.round(demo.waypoints[0])
    end = np.round(start + 30.0 * pull / np.linalg.norm(pull))  # two clicks: the contact and 30 px on
    argv = ["transfer", "--rgb", str(tmp_path / "rgb.png"), "--mask", str(tmp_path / "mask.png"),
            "--instruction", "open the drawer", "--demo", str(tmp_path / "demo.png"),
            "--demo-start", f"{start[0]:.0f},{start[1]:.0f}", "--demo-end", f"{end[0]:.0f},{end[1]:.0f}",
            "--demo-mask", str(tmp_path / "demo_mask.png"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert cli.main(argv) == 0
    assert "transferred from the demonstration" in capsys.readouterr().out
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert np.abs(np.array(result["contact_2d"]) - (start + shift)).max() <= 2.0
    expected = (end - start) / np.linalg.norm(end - start)
    assert np.degrees(np.arccos(np.clip(np.dot(result["direction_2d"], expected), -1, 1))) < 10.0
    demonstration = result["demonstration"]
    assert demonstration["memory"] is None and demonstration["provenance"]["mask"] == "given"
    assert result["scores"]["geometric"] == [] and (tmp_path / "out" / "transfer.png").is_file()

    # The same demonstration as a record of a memory: --demo RECORD_ID --memory MEM.
    store = MemoryStore.open(tmp_path / "memory", create=True)
    other = draw_synthetic_object("drawer", 8, 160, 120)  # a record retrieval might have preferred
    add_demonstration_image(store, other.image, "open the drawer", other.waypoints[0], other.waypoints[-1])
    record = add_demonstration_image(store, demo.image, "open the drawer", start, end, demo.mask)
    argv = ["transfer", "--rgb", str(tmp_path / "rgb.png"), "--mask", str(tmp_path / "mask.png"),
            "--instruction", "open the drawer", "--demo", record.record_id, "--memory", str(store.root),
            "--out", str(tmp_path / "by_id")]  # fmt: skip
    assert cli.main(argv) == 0
    by_id = json.loads((tmp_path / "by_id" / "result.json").read_text())
    assert by_id["retrieved_record"] == record.record_id and by_id["contact_2d"] == result["contact_2d"]
    assert by_id["demonstration"]["memory"] == str(store.root)
    # A retrieval flag makes no sense without retrieval; a lone click is no demonstration.
    assert cli.main([*argv, "--no-semantic-filter"]) == 2
    assert "do not apply to --demo" in capsys.readouterr().err
    assert cli.main([*argv[:-6], "--demo-start", "3,4", "--out", str(tmp_path / "x")]) == 2
    assert "go with --demo IMAGE" in capsys.readouterr().err


def test_simulate_demo_arguments_fail_in_one_line_before_any_model_loads(tmp_path, monkeypatch, capsys):
    import ram_drake.perception.features as features
    from ram_drake import cli

    def no_backend(name, **options):
        raise AssertionError("a model was loaded before the arguments were checked")

    monkeypatch.setattr(features, "make_backend", no_backend)
    base = ["simulate", "--task", TASK, "--out", str(tmp_path), "--no-meshcat"]
    assert cli.main([*base, "--demo", "000000-abc"]) == 2
    assert "needs the memory holding it" in capsys.readouterr().err
    assert cli.main([*base, "--demo", "000000-abc", "--memory", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli.main([*base, "--demo", "demo.png", "--affordance", "ram"]) == 2
    assert "drop --affordance" in capsys.readouterr().err
    assert cli.main([*base, "--demo", "demo.png", "--demo-start", "1,2", "--demo-end", "3"]) == 2
    assert "--demo-end must be 2 comma-separated pixel coordinates u,v" in capsys.readouterr().err
