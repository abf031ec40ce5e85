"""Automatic data collection into a memory, then RAM's perception in the loop on an unseen object."""

import numpy as np
import pytest

from ram_drake.evaluation.collect import collect_demonstrations, object_centric
from ram_drake.evaluation.episode import run_task_episode
from ram_drake.memory.sources.robot import extract_robot_record, load_robot_episode
from ram_drake.memory.store import MemoryStore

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


def test_the_saved_episode_extracts_to_the_same_record(collected):
    store, outcomes, _ = collected
    episode = load_robot_episode(outcomes[0].episode_file)
    again = object_centric(extract_robot_record(episode, episode_name="again"))
    record = store.get(outcomes[0].record_id)
    assert np.allclose(again.waypoints, record.waypoints)
    assert record.image_size == (again.image.shape[1], again.image.shape[0])
    assert max(record.image_size) == 384  # the object-centric crop RAM perceives in


def test_ram_perception_drives_an_episode_on_an_evaluation_object(collected):
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.pipeline import RamPerception

    store, outcomes, _ = collected
    perception = RamPerception(store, make_backend("default"))
    result = run_task_episode("open the drawer", seed=1, affordance="ram", perception=perception)
    assert result["split"] == "evaluation"
    used = result["affordance_world"]
    assert used["retrieved_record"] == outcomes[0].record_id
    assert set(used["stage_ms"]) == {"encode", "retrieval", "transfer", "lifting"}
    assert np.isclose(np.linalg.norm(used["direction"]), 1.0)
    # Whatever the outcome, the episode ends with the task's verdict and the sequencer's account.
    assert result["sequencer"]["phase"] in ("done", "failed")
    assert isinstance(result["success"], bool)
