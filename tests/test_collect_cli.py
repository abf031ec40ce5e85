"""`ram-drake collect` reports per task what the expert added, and warns of tasks left without a record."""

import numpy as np

from ram_drake.cli import main
from ram_drake.evaluation import collect
from ram_drake.evaluation.collect import CollectionOutcome
from ram_drake.memory.store import MemoryStore


def fake_collection(store, tasks, episodes, **kwargs):
    """Two drawer episodes (one added as a record) and two failed cabinet episodes."""
    image = np.zeros((32, 32, 3), dtype=np.uint8)
    mask = np.zeros((32, 32), dtype=bool)
    mask[8:24, 8:24] = True
    record = store.append(
        task="open the drawer",
        object_name="drawer",
        source="robot",
        waypoints=np.array([[10.0, 10.0], [12.0, 20.0]]),
        image=image,
        mask=mask,
    )
    return [
        CollectionOutcome("open the drawer", 0, record.record_id),
        CollectionOutcome("open the drawer", 1, reason="the expert failed (stalled)"),
        CollectionOutcome("close the cabinet", 0, reason="the expert failed (lost the grasp)"),
        CollectionOutcome("close the cabinet", 1, reason="the expert failed (lost the grasp)"),
    ]


def test_collect_prints_a_per_task_table_and_warns_of_tasks_without_records(monkeypatch, capsys, tmp_path):
    seen = {}

    def run(store, tasks, episodes, **kwargs):
        seen["tasks"], seen["episodes"] = tasks, episodes
        return fake_collection(store, tasks, episodes, **kwargs)

    monkeypatch.setattr(collect, "collect_demonstrations", run)
    assert main(["collect", str(tmp_path / "memory")]) == 0
    out, err = capsys.readouterr()
    assert len(seen["tasks"]) == 13 and seen["episodes"] == 5  # the whole suite by default
    rows = {
        line.split("  ")[0]: line.split()[-3:]
        for line in out.splitlines()
        if line.startswith(("open", "close"))
    }
    assert rows == {"open the drawer": ["2", "1", "1"], "close the cabinet": ["2", "0", "0"]}
    assert "1 of 4 episodes are records" in out
    assert "warning: no record of 'close the cabinet'" in err and "open the drawer" not in err
    assert len(MemoryStore.open(tmp_path / "memory")) == 1


def test_collect_rejects_a_non_positive_episode_count(capsys, tmp_path):
    assert main(["collect", str(tmp_path / "memory"), "--episodes", "0"]) == 2
    assert "--episodes must be at least 1" in capsys.readouterr().err
