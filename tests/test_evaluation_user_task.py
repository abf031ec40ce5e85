"""A user's own task (ram-drake tasks add) can be run as an episode like the built-in ones."""

from test_tasks_cli import toolbox_spec

from ram_drake.cli import main
from ram_drake.evaluation.episode import find_task, prepare_task_episode


def test_user_task_resolves_and_builds_an_episode(tmp_path, monkeypatch):
    assets = tmp_path / "assets"
    assets.mkdir()
    task_dir = tmp_path / "tasks"
    assert main(["tasks", "add", str(toolbox_spec(assets)), "--task-dir", str(task_dir)]) == 0
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(task_dir))
    assert find_task("open the toolbox").name == "open the toolbox"
    assert find_task("please open the drawer").name == "open the drawer"  # built-ins still resolve
    run = prepare_task_episode(
        "open the toolbox", seed=find_task("open the toolbox").instances("evaluation")[0]
    )
    assert run.plant.HasModelInstanceNamed(run.episode.target.model_instance)
    assert run.diagram.HasSubsystemNamed("oracle") and run.diagram.HasSubsystemNamed("sequencer")
