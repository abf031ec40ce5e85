"""`ram-drake collect` reports per task what the expert added, and warns of tasks left without a record."""

from ram_drake.cli import main
from ram_drake.evaluation import collect
from ram_drake.evaluation.collect import CollectionOutcome
from ram_drake.memory.store import MemoryStore
from tests.doubles.results import fake_collection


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


def test_collect_with_ram_keeps_episodes_without_a_memory(monkeypatch, capsys, tmp_path):
    from ram_drake.evaluation import commands

    seen = {}

    def run(store, tasks, episodes, **kwargs):
        seen.update(kwargs, store=store, tasks=tasks)
        kept = str(tmp_path / "episodes" / "open_the_drawer_memory_005_ram.npz")
        return [
            CollectionOutcome("open the drawer", 5, episode_file=kept),
            CollectionOutcome("open the drawer", 6, reason="RAM failed (stalled)"),
        ]

    monkeypatch.setattr(collect, "collect_demonstrations", run)
    monkeypatch.setattr(commands, "load_perception", lambda memory, backend: ("perception", memory, backend))
    monkeypatch.setattr(commands, "perception_spec", lambda memory, backend: ("spec", memory, backend))
    arguments = ["collect", "--affordance", "ram", "--perception-memory", str(tmp_path / "src")]
    arguments += [
        "--task",
        "open the drawer",
        "--keep-episodes",
        str(tmp_path / "episodes"),
        "--first-seed",
        "5",
    ]
    assert main(arguments) == 0
    out = capsys.readouterr().out
    assert seen["store"] is None and seen["affordance"] == "ram" and seen["first_seed"] == 5
    assert seen["perception"] == ("perception", tmp_path / "src", "default")
    assert seen["episodes_dir"] == tmp_path / "episodes" and seen["record_period"] == 0.2
    assert "open the drawer         2     1" in out and "1 of 2 episodes are kept in" in out


def test_collect_rejects_inconsistent_drivers(capsys, tmp_path):
    source = ["--perception-memory", str(tmp_path / "src")]
    cases = [
        (["collect", "--affordance", "ram"], "--affordance ram needs --perception-memory SRC"),
        (["collect", "--affordance", "ram", *source], "give MEMORY or --keep-episodes DIR"),
        (["collect"], "collecting with the expert needs MEMORY"),
        (["collect", str(tmp_path / "memory"), *source], "--perception-memory is for --affordance ram"),
    ]
    for arguments, message in cases:
        assert main(arguments) == 2, arguments
        assert message in capsys.readouterr().err
    assert not (tmp_path / "memory").exists()
