"""`ram-drake tasks list|show|add`, through the real CLI entry point, and user task specs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ram_drake.cli import main
from ram_drake.station.models import make_parser
from ram_drake.tasks.objects.sdf_model import Box, Joint, Link, Part, model_sdf
from ram_drake.tasks.registry import TaskError, resolve_task
from ram_drake.tasks.user_tasks import TaskSpecError, add_user_task, available_tasks, load_task_spec

REPO = Path(__file__).resolve().parents[1]
GREY = (0.5, 0.5, 0.5, 1.0)


def write_toolbox(directory: Path) -> Path:
    """A user asset: a box with a lid hinged at its back (x = 0.3 m, z = 0.2 m), a bar on the lid."""
    body = Link("base", [Part("box", Box((0.3, 0.4, 0.2)), (0.15, 0.0, 0.1), 300.0, GREY)])
    lid = Link(
        "lid",
        [
            Part("slab", Box((0.3, 0.4, 0.01)), (-0.15, 0.0, 0.005), 500.0, GREY),
            Part("bar", Box((0.014, 0.12, 0.014)), (-0.27, 0.0, 0.04), 2700.0, GREY),
        ],
        xyz=(0.3, 0.0, 0.2),
    )
    hinge = Joint("lid_hinge", "revolute", "base", "lid", (0.0, 1.0, 0.0), 0.0, 1.6, 0.1)
    path = directory / "toolbox.sdf"
    path.write_text(model_sdf("toolbox", [body, lid], [hinge], "a user's toolbox"))
    return path


def toolbox_spec(directory: Path, **changes) -> Path:
    write_toolbox(directory)
    spec = {
        "name": "open the toolbox",
        "paraphrases": ["lift the toolbox lid"],
        "kind": "open",
        "success_threshold": 30,
        "threshold_unit": "deg",
        "time_limit": 20,
        "pose_range": {"x": [0.55, 0.6], "y": [-0.05, 0.05], "yaw_deg": [-10, 10]},
        "object": {
            "category": "toolbox",
            "file": "toolbox.sdf",
            "base_body": "base",
            "fixed": True,
            "joint": {
                "name": "lid_hinge",
                "type": "revolute",
                "axis_O": [0, 1, 0],
                "origin_O": [0.3, 0, 0.2],
                "lower": 0.0,
                "upper": 1.6,
                "damping": 0.1,
                "friction": 0.05,
            },
            "handle": {
                "body": "lid",
                "size": [0.014, 0.12, 0.014],
                "translation": [-0.27, 0, 0.04],
                "p_OB": [0.3, 0, 0.2],
            },
            "footprint_radius": 0.36,
        },
    }
    for key, value in changes.items():
        if key.startswith("object."):
            spec["object"][key.split(".", 1)[1]] = value
        else:
            spec[key] = value
    path = directory / "toolbox.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_tasks_list_json_lists_the_13_tasks(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(tmp_path / "no-user-tasks"))
    assert main(["tasks", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 13
    first = rows[0]
    assert first["name"] == "open the drawer" and first["category"] == "drawer"
    assert first["paraphrases"] and first["memory_instances"] == 10 and first["evaluation_instances"] == 10
    assert (first["success_threshold"], first["threshold_unit"]) == (0.15, "m")
    assert not any(row["user"] for row in rows)


def test_tasks_list_runs_as_a_subprocess(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "ram_drake.cli", "tasks", "list", "--task-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert result.returncode == 0, result.stderr
    assert "pickup the bottle" in result.stdout and "held 1 s" in result.stdout


def test_tasks_show_resolves_an_instruction(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(tmp_path / "no-user-tasks"))  # not the developer's own
    args = [
        "tasks",
        "show",
        "please open the drawer to find utensils",
        "--seed",
        "2",
        "--cache-dir",
        str(tmp_path),
    ]
    assert main(args) == 0
    episode = json.loads(capsys.readouterr().out)
    assert episode["task"] == "open the drawer" and episode["seed"] == 2
    [drawer] = episode["objects"]
    assert drawer["joint"]["type"] == "prismatic" and Path(drawer["file"].removeprefix("file://")).is_file()


def test_tasks_show_of_an_unknown_instruction_exits_2(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(tmp_path / "no-user-tasks"))
    assert main(["tasks", "show", "water the plants"]) == 2
    assert "names none of the objects" in capsys.readouterr().err


def test_tasks_add_stores_a_user_task_that_lists_resolves_and_simulates(capsys, tmp_path):
    assets = tmp_path / "assets"
    assets.mkdir()
    spec = toolbox_spec(assets)
    task_dir = tmp_path / "tasks"
    assert main(["tasks", "add", str(spec), "--task-dir", str(task_dir)]) == 0
    assert "added user task" in capsys.readouterr().out
    assert main(["tasks", "list", "--json", "--task-dir", str(task_dir)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 14 and rows[0]["name"] == "open the toolbox" and rows[0]["user"]
    assert rows[0]["memory_instances"] == 0 and rows[0]["evaluation_instances"] == 1

    task = resolve_task("lift the toolbox lid please", available_tasks(task_dir))
    assert task.name == "open the toolbox"
    episode = task.make_episode(3)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.005, discrete_contact_approximation="sap"), builder
    )
    ProcessModelDirectives(ModelDirectives(directives=episode.directives), plant, make_parser(plant))
    plant.Finalize()
    simulator = Simulator(builder.Build())
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    episode.set_initial_state(plant, context)
    monitor = episode.make_success_monitor()
    monitor.update(0.0, plant, context)
    simulator.AdvanceTo(0.5)
    assert not monitor.update(0.5, plant, context)
    assert monitor.dof_value == pytest.approx(0.0, abs=1e-3)  # gravity holds the lid shut
    q = plant.GetPositions(context)
    q[plant.GetJointByName("lid_hinge").position_start()] = np.radians(31)
    plant.SetPositions(context, q)
    assert monitor.update(0.6, plant, context)
    with pytest.raises(TaskError, match="no memory instances"):
        task.make_episode(0, split="memory")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"object.base_body": "chassis"}, "base_body 'chassis' is not a body"),
        (
            {
                "object.joint": {
                    "name": "hinge",
                    "type": "revolute",
                    "axis_O": [0, 1, 0],
                    "origin_O": [0, 0, 0],
                    "lower": 0,
                    "upper": 1,
                }
            },
            "'hinge' is not a joint",
        ),
        (
            {
                "threshold_unit": "fraction",  # deg would not fit a prismatic joint at all
                "object.joint": {
                    "name": "lid_hinge",
                    "type": "prismatic",
                    "axis_O": [0, 1, 0],
                    "origin_O": [0, 0, 0],
                    "lower": 0,
                    "upper": 1,
                },
            },
            "is revolute in the model",
        ),
        (
            {
                "object.joint": {
                    "name": "lid_hinge",
                    "type": "revolute",
                    "axis_O": [0, 1, 0],
                    "origin_O": [0, 0, 0],
                    "lower": 0,
                    "upper": 2.5,
                }
            },
            "exceeds the model's joint limits",
        ),
        ({"kind": "wiggle"}, "kind 'wiggle'"),
        ({"threshold_unit": "inch"}, "threshold_unit 'inch'"),
        ({"kind": "pickup"}, "needs an object without a joint"),
        ({"object.file": "missing.sdf"}, "does not exist"),
        ({"name": "open the drawer"}, "built-in task"),
        ({"pose_range": {"x": [0.6, 0.5], "y": [0, 0], "yaw_deg": [0, 0]}}, "exceeds high"),
        ({"object.category": "table"}, "taken by the station"),
    ],
)
def test_bad_user_specs_name_what_is_wrong(changes, message, tmp_path):
    spec = toolbox_spec(tmp_path, **changes)
    with pytest.raises(TaskSpecError, match=message):
        add_user_task(spec, tmp_path / "tasks")


def test_a_bad_spec_in_the_task_directory_is_skipped_with_a_warning(capsys, tmp_path, monkeypatch):
    # Once the first bad file raised, so a stale bad.yaml broke every `tasks list` and `tasks show`.
    assets = tmp_path / "assets"
    assets.mkdir()
    task_dir = tmp_path / "tasks"
    add_user_task(toolbox_spec(assets), task_dir)
    (task_dir / "bad.yaml").write_text(yaml.safe_dump({"name": "wiggle the toolbox", "kind": "wiggle"}))
    (task_dir / "broken.yaml").write_text("name: [unclosed\n")
    assert main(["tasks", "list", "--json", "--task-dir", str(task_dir)]) == 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert len(rows) == 14 and rows[0]["name"] == "open the toolbox"
    assert "bad.yaml" in captured.err and "broken.yaml" in captured.err and "skipping" in captured.err
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(task_dir))
    assert main(["tasks", "show", "open the drawer", "--cache-dir", str(tmp_path / "cache")]) == 0
    assert json.loads(capsys.readouterr().out)["task"] == "open the drawer"


def test_a_spec_written_into_the_task_directory_is_checked_against_its_model(capsys, tmp_path):
    # `tasks add` checks a spec against its model; a spec copied in by hand (here with the joint's
    # axis reversed) was loaded without that check and failed later without a reason.
    task_dir = added_toolbox(tmp_path, capsys)
    stored = next(task_dir.glob("*.yaml"))
    data = yaml.safe_load(stored.read_text())
    data["object"]["joint"]["axis_O"] = [0, -1, 0]
    stored.write_text(yaml.safe_dump(data))
    assert main(["tasks", "list", "--json", "--task-dir", str(task_dir)]) == 0
    captured = capsys.readouterr()
    assert len(json.loads(captured.out)) == 13  # the built-in tasks only
    assert "skipping the user task spec" in captured.err and "the model's joint axis reversed" in captured.err


FREE_OBJECT = {  # the toolbox as one free body without a joint, for pickup specs
    "category": "toolbox",
    "file": "toolbox.sdf",
    "base_body": "base",
    "fixed": False,
    "handle": {"body": "base", "size": [0.3, 0.4, 0.2], "translation": [0.15, 0, 0.1]},
}
HINGE = {
    "name": "lid_hinge",
    "type": "revolute",
    "axis_O": [0, 1, 0],
    "origin_O": [0.3, 0, 0.2],
    "lower": 0.0,
    "upper": 1.6,
}
HANDLE = {"body": "lid", "size": [0.014, 0.12, 0.014], "translation": [-0.27, 0, 0.04]}
LID_BAR = dict(HANDLE, p_OB=[0.3, 0, 0.2])


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"threshold_unit": "m"}, "threshold_unit 'm' does not fit a revolute joint"),
        (
            {"kind": "pickup", "threshold_unit": "deg", "object": FREE_OBJECT},
            "'deg' does not fit a lift height",
        ),
        ({"kind": "pickup", "threshold_unit": "m", "object": dict(FREE_OBJECT, fixed=True)}, "must be free"),
        ({"initial_open_fraction": [1.5, 2]}, r"initial_open_fraction \[1.5, 2.0\] must lie within \[0, 1\]"),
        ({"initial_open_fraction": [-0.1, 0.5]}, "must lie within"),
        ({"num_distractors": [-1, 2]}, "num_distractors .* whole numbers >= 0"),
        ({"num_distractors": [0, 1.5]}, "whole numbers"),
        ({"success_threshold": "far"}, "success_threshold: 'far' is invalid"),
        ({"time_limit": [20]}, "time_limit: .* is invalid"),
        ({"success_threshold": -5}, "must be positive"),
        ({"paraphrases": "lift the lid"}, "paraphrases must be a list"),
        ({"pose_range": {"x": [0.5, 0.6]}}, r"pose_range: missing field\(s\) \['y', 'yaw_deg'\]"),
        ({"pose_range": {"x": [0.5, "a"], "y": [0, 0], "yaw_deg": [0, 0]}}, r"pose_range.x: 'a' is invalid"),
        ({"object.joint": dict(HINGE, axis_O=1.0)}, r"object.joint.axis_O: 1.0 is invalid \(expected 3"),
        ({"object.joint": dict(HINGE, axis_O=[0, 2, 0])}, "axis_O: .* is not a unit vector"),
        ({"object.joint": dict(HINGE, lower="low")}, "object.joint.lower: 'low' is invalid"),
        ({"object.joint": dict(HINGE, damping=-1)}, "joint.damping: -1.0 is negative"),
        ({"object.joint": dict(HINGE, type=[1, 2])}, "joint.type"),
        ({"object.handle": dict(HANDLE, closing_axis=[0, 0, 0])}, "closing_axis: .* is not a unit vector"),
        ({"object.handle": dict(HANDLE, size=[0.01, 0, 0.01])}, "handle.size: .* must be positive"),
        ({"object.handle": dict(HANDLE, translation=[0, 0])}, r"handle.translation: .* \(expected 3"),
        ({"object.footprint_radius": "big"}, "object.footprint_radius: 'big' is invalid"),
        ({"object.footprint_radius": 0}, "footprint_radius: 0.0 must be positive"),
        ({"object.parameters": 5}, "object.parameters: expected a mapping"),
        ({"object.fixed": "false"}, "object.fixed: 'false' is not true or false"),
    ],
)
def test_under_specified_user_specs_are_rejected_at_load_naming_the_field(changes, message, tmp_path):
    # Each was once accepted (and failed later, or was silently misread) or raised a bare error.
    spec = toolbox_spec(tmp_path, **changes)
    with pytest.raises(TaskSpecError, match=message):
        load_task_spec(spec)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"object.joint": dict(HINGE, axis_O=[0, -1, 0])},
            r"axis_O \[0.0, -1.0, 0.0\] is the model's joint axis rev",
        ),
        ({"object.joint": dict(HINGE, axis_O=[1, 0, 0])}, r"not the model's joint axis, \[0.0, 1.0, 0.0\]"),
        ({"object.joint": dict(HINGE, origin_O=[0.3, 0, 0.5])}, "is 0.300 m off the model's hinge line"),
        ({"object.joint": dict(HINGE, upper=90)}, "upper: 90 looks like degrees"),
        ({"object.handle": dict(LID_BAR, translation=[-1.27, 0, 0.04])}, "0.97 m from O .* outside the obj"),
        ({"object.handle": dict(LID_BAR, body="base")}, r"'base' does not move .* moves \['lid'\]"),
        (
            {"object.handle": dict(LID_BAR, translation=[-0.27, 0, 1.04])},
            "is 0.99 m from body 'lid''s geometry",
        ),
        (
            {"object.handle": dict(LID_BAR, translation=[-0.27, 0, -0.46])},
            "is 0.46 m from body 'lid''s geometry",
        ),
        (
            {"object.handle": dict(LID_BAR, translation=[-0.57, 0, 0.04]), "object.footprint_radius": 0.5},
            "is 0.27 m from body 'lid''s geometry",
        ),
        ({"object.handle": dict(LID_BAR, p_OB=[0.3, 0, 0.1])}, r"model puts body 'lid' at \[0.3, 0.0, 0.2\]"),
        ({"object.handle": dict(LID_BAR, rpy=[0, 0, 90])}, r"rpy\[2\]: 90 looks like degrees"),
        (
            {"pose_range": {"x": [1.2, 1.4], "y": [0, 0], "yaw_deg": [0, 0]}},
            r"x \[1.2, 1.4\] puts the object off",
        ),
        ({"pose_range": {"x": [0.6, 0.6], "y": [0.3, 0.4], "yaw_deg": [0, 0]}}, "within y = -0.32..0.32 m"),
    ],
)
def test_a_spec_that_disagrees_with_its_model_or_the_table_says_what_is_wrong(changes, message, tmp_path):
    # Each was accepted silently before (issue 13); the episode then failed without a reason.
    spec = toolbox_spec(tmp_path, **changes)
    with pytest.raises(TaskSpecError, match=message):
        add_user_task(spec, tmp_path / "tasks")
    assert not (tmp_path / "tasks").exists()


def test_a_massless_moving_body_is_refused(tmp_path):
    spec = toolbox_spec(tmp_path)
    model = tmp_path / "toolbox.sdf"
    text = model.read_text()
    lid = text.index('<link name="lid"')
    start, end = text.index("<inertial>", lid), text.index("</inertial>", lid) + len("</inertial>")
    inertia = "".join(f"<{name}>0</{name}>" for name in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
    model.write_text(
        text[:start] + f"<inertial><mass>0</mass><inertia>{inertia}</inertia></inertial>" + text[end:]
    )
    with pytest.raises(TaskSpecError, match=r"bodies \['lid'\] moved by joint 'lid_hinge' have zero mass"):
        add_user_task(spec, tmp_path / "tasks")


def test_a_handle_out_of_camera0s_view_is_a_warning(capsys, tmp_path):
    spec = toolbox_spec(tmp_path, pose_range={"x": [0.0, 0.6], "y": [0.3, 0.3], "yaw_deg": [0, 0]})
    assert main(["tasks", "add", str(spec), "--task-dir", str(tmp_path / "tasks")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ram-drake: warning: task 'open the toolbox': at x = 0 m, y = 0.3 m" in err[0]
    assert "outside camera0's image" in err[0]


def test_a_bad_spec_value_through_the_cli_exits_2_naming_the_field(capsys, tmp_path):
    spec = toolbox_spec(tmp_path, **{"object.parameters": 5})  # once a TypeError traceback
    assert main(["tasks", "add", str(spec), "--task-dir", str(tmp_path / "tasks")]) == 2
    assert "object.parameters" in capsys.readouterr().err


def test_numbers_yaml_reads_as_strings_and_unit_axes_to_rounding_are_accepted(tmp_path):
    joint = dict(HINGE, axis_O=[0, 0.99999, 0], damping="1e-3")  # YAML reads 1e-3 as a string
    task = load_task_spec(toolbox_spec(tmp_path, **{"object.joint": joint}))
    assert task.source.description.joint.damping == 1e-3
    assert np.linalg.norm(task.source.description.joint.axis_O) == pytest.approx(1.0)


def test_a_pickup_spec_on_a_free_object_loads(tmp_path):
    task = load_task_spec(toolbox_spec(tmp_path, kind="pickup", threshold_unit="m", object=FREE_OBJECT))
    assert task.kind == "pickup" and not task.source.description.fixed


def test_a_spec_with_unknown_fields_is_rejected(tmp_path):
    spec = toolbox_spec(tmp_path, colour="red")
    with pytest.raises(TaskSpecError, match=r"unknown field\(s\) \['colour'\]"):
        load_task_spec(spec)


def test_a_bad_spec_through_the_cli_exits_2(capsys, tmp_path):
    spec = toolbox_spec(tmp_path, kind="wiggle")
    assert main(["tasks", "add", str(spec), "--task-dir", str(tmp_path / "tasks")]) == 2
    assert "kind 'wiggle'" in capsys.readouterr().err


def test_tasks_export_writes_every_requested_instance(capsys, tmp_path):
    assert (
        main(
            [
                "tasks",
                "export",
                str(tmp_path),
                "--category",
                "mug",
                "--category",
                "drawer",
                "--split",
                "evaluation",
            ]
        )
        == 0
    )
    assert "wrote 20 objects" in capsys.readouterr().out
    assert len(list((tmp_path / "evaluation").glob("mug_*.sdf"))) == 10
    descriptions = list((tmp_path / "evaluation").glob("drawer_*.yaml"))
    assert len(descriptions) == 10
    assert yaml.safe_load(descriptions[0].read_text())["joint"]["type"] == "prismatic"
    assert main(["tasks", "export", str(tmp_path), "--category", "toaster"]) == 2


def added_toolbox(tmp_path, capsys) -> Path:
    """The toolbox added as a user task in tmp_path/tasks; returns that directory."""
    assets = tmp_path / "assets"
    assets.mkdir()
    assert main(["tasks", "add", str(toolbox_spec(assets)), "--task-dir", str(tmp_path / "tasks")]) == 0
    capsys.readouterr()
    return tmp_path / "tasks"


def test_a_built_in_task_name_is_found_without_reading_the_user_task_directory(tmp_path, monkeypatch):
    import ram_drake.tasks.user_tasks as user_tasks

    monkeypatch.setattr(user_tasks, "load_task_spec", lambda path: pytest.fail(f"read {path}"))
    task_dir = tmp_path / "tasks"
    task_dir.mkdir()
    (task_dir / "mine.yaml").write_text("name: open the toolbox\n")
    assert user_tasks.find_task("open the drawer", task_dir).name == "open the drawer"
    with pytest.raises(TaskSpecError, match="does not exist"):  # a wrong --task-dir is still an error
        user_tasks.find_task("open the drawer", tmp_path / "absent")


def test_a_user_task_name_reads_only_its_own_spec(tmp_path, capsys, monkeypatch):
    # Each spec is checked against its model when read (~70 ms each): a lookup by name read them all.
    import ram_drake.tasks.user_tasks as user_tasks

    task_dir = added_toolbox(tmp_path, capsys)
    (task_dir / "another.yaml").write_text("name: wiggle the toolbox\n")
    read = []
    load = user_tasks.load_task_spec
    monkeypatch.setattr(user_tasks, "load_task_spec", lambda path: read.append(path.name) or load(path))
    assert user_tasks.find_task("open the toolbox", task_dir).name == "open the toolbox"
    assert read == ["open_the_toolbox.yaml"]
    assert user_tasks.find_task("lift the toolbox lid", task_dir).name == "open the toolbox"  # every spec
    assert "another.yaml" in read


def test_no_task_matches_says_where_user_tasks_come_from(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(tmp_path / "no-user-tasks"))
    for argv in (["simulate", "--task", "open the toolbox"], ["tasks", "show", "open the toolbox"]):
        assert main([*argv, "--no-meshcat"] if argv[0] == "simulate" else argv) == 2
        err = capsys.readouterr().err
        assert (
            "no task matches 'open the toolbox'" in err and "`ram-drake tasks list` shows every task" in err
        )
        assert (
            f"user tasks are read from {tmp_path / 'no-user-tasks'} (--task-dir DIR or $RAM_DRAKE_TASKS"
            in err
        )


def test_simulate_takes_a_user_task_from_task_dir(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("RAM_DRAKE_TASKS", str(tmp_path / "no-user-tasks"))
    task_dir = added_toolbox(tmp_path, capsys)
    argv = ["simulate", "--task", "lift the toolbox lid", "--task-dir", str(task_dir), "--duration", "0.05"]
    assert main([*argv, "--no-meshcat", "--json", "--out", str(tmp_path / "out")]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["task"] == "open the toolbox" and result["sim_time_s"] == pytest.approx(0.05, abs=0.01)


def test_a_user_task_whose_model_was_deleted_fails_before_collect_creates_the_store(capsys, tmp_path):
    task_dir = added_toolbox(tmp_path, capsys)
    for model in (tmp_path / "assets").iterdir():
        model.unlink()
    memory = tmp_path / "memory"
    argv = [
        "collect",
        str(memory),
        "--task",
        "open the toolbox",
        "--task-dir",
        str(task_dir),
        "--split",
        "evaluation",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "does not exist (moved or deleted since the task was added?" in err
    assert not memory.exists()


def test_collect_on_an_evaluation_only_user_task_fails_before_creating_the_store(capsys, tmp_path):
    task_dir = added_toolbox(tmp_path, capsys)
    memory = tmp_path / "memory"
    assert main(["collect", str(memory), "--task", "open the toolbox", "--task-dir", str(task_dir)]) == 2
    err = capsys.readouterr().err
    assert "tasks ['open the toolbox'] have no memory-split objects" in err and "--split evaluation" in err
    assert not memory.exists()
