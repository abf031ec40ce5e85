"""Automatic data collection into a memory, then RAM's perception in the loop on an unseen object."""

import json

import numpy as np
import pytest

from ram_drake import panda
from ram_drake.evaluation.collect import collect_demonstrations, object_centric
from ram_drake.evaluation.episode import run_task_episode
from ram_drake.evaluation.export import export_lerobot
from ram_drake.memory.sources.robot import extract_robot_record, load_robot_episode
from ram_drake.memory.store import MemoryStore
from ram_drake.tasks.registry import get_task

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    root = tmp_path_factory.mktemp("collect")
    store = MemoryStore.open(root / "memory", create=True)
    lines = []
    outcomes = collect_demonstrations(
        store, ["open the drawer"], 1, episodes_dir=root / "episodes", progress=lines.append
    )
    return store, outcomes, lines


def test_an_expert_episode_becomes_a_robot_record(collected):
    store, outcomes, lines = collected
    assert len(outcomes) == 1 and outcomes[0].record_id is not None, outcomes[0].reason
    assert lines == [f"[1/1] open_the_drawer_memory_000: added {outcomes[0].record_id}"]
    record = store.get(outcomes[0].record_id)
    assert record.source == "robot" and record.task == "open the drawer" and record.object_name == "drawer"
    mask = store.load_mask(record)
    u, v = np.round(record.contact).astype(int)
    near = mask[max(v - 3, 0) : v + 4, max(u - 3, 0) : u + 4]
    assert near.any(), "the contact (the gripper closing) should lie on the drawer"
    assert len(record.waypoints) >= 3
    # Pulling a drawer brings the hand towards camera0 (behind the robot): down the image.
    assert record.waypoints[-1][1] > record.waypoints[0][1]


def test_worker_processes_collect_the_same_records_in_seed_order(collected, tmp_path):
    store, outcomes, _ = collected
    parallel = MemoryStore.open(tmp_path / "memory", create=True)
    lines = []
    again = collect_demonstrations(parallel, ["open the drawer"], 2, progress=lines.append, workers=2)
    assert [outcome.seed for outcome in again] == [0, 1] and all(o.record_id for o in again), again
    assert [line.split(":")[0] for line in lines] == [
        "[1/2] open_the_drawer_memory_000",
        "[2/2] open_the_drawer_memory_001",
    ]
    first, second = (parallel.get(outcome.record_id) for outcome in again)
    assert first.provenance["seed"] == 0 and second.provenance["seed"] == 1
    assert np.allclose(first.waypoints, store.get(outcomes[0].record_id).waypoints)


def test_the_saved_episode_extracts_to_the_same_record(collected):
    store, outcomes, _ = collected
    episode = load_robot_episode(outcomes[0].episode_file)
    again = object_centric(extract_robot_record(episode, episode_name="again"))
    record = store.get(outcomes[0].record_id)
    assert np.allclose(again.waypoints, record.waypoints)
    assert record.image_size == (again.image.shape[1], again.image.shape[0])
    assert max(record.image_size) == 384  # the object-centric crop RAM perceives in


def test_the_recording_holds_the_joint_state_and_the_commanded_torques(collected):
    _, outcomes, _ = collected
    episode = load_robot_episode(outcomes[0].episode_file)
    np.testing.assert_allclose(np.diff(episode.time), 0.2, atol=1e-9)
    assert np.all((episode.q >= panda.Q_MIN - 0.01) & (episode.q <= panda.Q_MAX + 0.01))  # soft limits
    # q is the state the recorded TCP belongs to: the TCP from q (DH kinematics) is p_WE up to the base.
    p_BE = np.array([panda.forward_kinematics_dh(q)[-1][:3, 3] for q in episode.q])
    assert np.ptp(episode.p_WE - p_BE, axis=0).max() < 1e-6
    assert np.all(np.abs(episode.tau_commanded) <= panda.TAU_MAX + 1e-9)
    assert np.abs(episode.tau_commanded).max() > 1.0 and np.abs(episode.dq).max() > 0.05
    closed = np.flatnonzero(episode.gripper > 0.5)
    assert episode.hand_width[closed[-1]] < episode.hand_width[0] - 0.02  # the hand closed on the handle


@pytest.fixture(scope="module")
def perception(collected):
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.pipeline import RamPerception

    return RamPerception(collected[0], make_backend("default"))


def test_ram_perception_drives_an_episode_on_an_evaluation_object(collected, perception, tmp_path):
    _, outcomes, _ = collected
    result = run_task_episode(
        "open the drawer", seed=1, affordance="ram", perception=perception, out_dir=tmp_path
    )
    assert result.split == "evaluation"
    used = result.affordance_world
    assert used.info["retrieved_record"] == outcomes[0].record_id
    assert set(used.info["stage_ms"]) == {"encode", "retrieval", "transfer", "lifting"}
    assert np.isclose(np.linalg.norm(used.direction_W), 1.0)
    assert result.to_dict()["affordance_world"]["retrieved_record"] == outcomes[0].record_id
    # Whatever the outcome, the episode ends with the task's verdict and the sequencer's account.
    assert result.simulation.phase in ("done", "failed")
    assert isinstance(result.success, bool)
    # ... and every stage's diagnostics against the truth, naming the first wrong stage of a failure.
    diagnostics = result.diagnostics
    retrieval = diagnostics.perception.retrieval
    assert retrieval.task_match and retrieval.object_match
    assert diagnostics.perception.transfer.dtm_crop_px >= 0.0
    assert 0.0 <= diagnostics.perception.lifting.direction_error_deg <= 180.0
    assert (diagnostics.failed_stage is None) == result.success
    assert diagnostics.execution.grasp.found == ("pregrasp" in [p for _, p in result.simulation.phases])
    assert (tmp_path / "perception.png").stat().st_size > 10_000
    assert result.outputs["perception panel"] == str(tmp_path / "perception.png")
    written = json.loads((tmp_path / "result.json").read_text())
    assert written == result.to_dict()  # the typed result, written as its JSON form


def test_the_perception_harness_measures_an_episodes_first_view(collected, perception, tmp_path):
    from ram_drake.evaluation.perception_harness import diagnose_scene, load_scene, render_scene, save_scene

    scene = render_scene("open the drawer", 0, "memory")
    save_scene(tmp_path / "scene.npz", scene)
    again = load_scene(tmp_path / "scene.npz")
    assert np.array_equal(again.mask, scene.mask)
    assert [part.name for part in again.truth.parts] == [part.name for part in scene.truth.parts]
    target_joint = get_task("open the drawer").make_episode(0, "memory").target.joint.name
    assert scene.truth.parts[0].name == f"drawer::{target_joint}"  # the target drawer first
    row = diagnose_scene(perception, again)
    # The memory's only record is this very episode's: retrieval, contact and pull are right.
    assert row["record"] == collected[1][0].record_id and row["retrieval_ok"]
    assert row["contact_on_part"] and row["contact_to_part_m"] < 0.02
    assert row["direction_error_deg"] < 30.0


def test_diagnose_perception_prints_a_table_and_writes_json(collected, tmp_path, capsys):
    import json

    from ram_drake.cli import main

    store = collected[0]
    argv = ["diagnose", "perception", "--memory", str(store.root), "--task", "open the drawer"]
    assert main([*argv, "--seeds", "0", "--out", str(tmp_path)]) == 0
    output = capsys.readouterr()
    assert "open the drawer" in output.out and "average" in output.out
    assert "not held out" in output.err  # seed 0's drawer is the memory's own instance
    report = json.loads((tmp_path / "perception.json").read_text())
    assert [row["seed"] for row in report["rows"]] == [0]
    assert report["summary"]["tasks"]["open the drawer"]["retrieval_ok_rate"] == 100.0


def test_ram_collects_its_own_successful_episode_for_a_lerobot_dataset(collected, perception, tmp_path):
    _, outcomes, _ = collected
    lines = []
    (outcome,) = collect_demonstrations(
        None,
        ["open the drawer"],
        1,
        episodes_dir=tmp_path / "episodes",
        progress=lines.append,
        affordance="ram",
        perception=perception,
    )
    assert outcome.episode_file is not None, outcome.reason
    assert lines == [f"[1/1] open_the_drawer_memory_000_ram: kept {outcome.episode_file}"]
    dataset = export_lerobot([outcomes[0].episode_file, outcome.episode_file], tmp_path / "dataset")
    episode = load_robot_episode(outcome.episode_file)
    assert dataset.episodes == 2 and dataset.fps == 5 and dataset.tasks == ["open the drawer"]
    assert dataset.frames == load_robot_episode(outcomes[0].episode_file).steps + episode.steps
    # Resuming reads the kept recording back instead of running the episode again.
    (again,) = collect_demonstrations(
        None,
        ["open the drawer"],
        1,
        episodes_dir=tmp_path / "episodes",
        affordance="ram",
        perception=perception,
    )
    assert again.episode_file == outcome.episode_file
