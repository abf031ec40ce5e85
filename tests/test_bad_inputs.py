"""Bad command-line inputs: each is one clear line naming what is wrong, exit status 2, refused before
a model, a store or a simulator is built (issue 13's list)."""

import importlib.util
import math

import numpy as np
import pytest
import torch
from PIL import Image

from ram_drake.cli import main
from ram_drake.evaluation.episode import run_task_episode
from ram_drake.geometry import GeometryError, load_depth_image
from ram_drake.perception.errors import WeightsFileError, WeightsNotFoundError
from ram_drake.perception.features import make_backend
from ram_drake.station.scenario import ScenarioError, load_scenario

WIDTH, HEIGHT = 40, 30


def refused_by_argparse(argv, capsys) -> str:
    """The error line of arguments argparse refuses (exit status 2)."""
    with pytest.raises(SystemExit) as exit:
        main(argv)
    assert exit.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


def failed(argv, capsys) -> str:
    """The error line of a command that fails with exit status 2 (one line, no traceback)."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "Traceback" not in err, err
    return err.strip().splitlines()[-1]


@pytest.fixture
def transfer_inputs(tmp_path, capsys):
    """An RGB image and a one-record memory: the arguments every transfer below shares (less --out)."""
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)).save(tmp_path / "rgb.png")
    memory = tmp_path / "memory"
    argv = ["memory", "add-custom", str(memory), "--image", str(tmp_path / "rgb.png"), "--task",
            "open the drawer", "--object", "drawer", "--start", "12,10", "--end", "30,10"]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    return ["transfer", "--rgb", str(tmp_path / "rgb.png"), "--instruction", "open the drawer",
            "--memory", str(memory)]  # fmt: skip


# Feature-backend weights that are not a checkpoint.


def test_default_backend_weights_path_to_a_text_file_names_the_file(tmp_path):
    (tmp_path / "notes.txt").write_text("not a checkpoint\n")
    with pytest.raises(WeightsFileError, match=r"notes.txt is not a model checkpoint"):
        make_backend("default", weights_path=str(tmp_path / "notes.txt"))
    with pytest.raises(WeightsFileError, match="is a directory"):
        make_backend("default", weights_path=str(tmp_path))
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        make_backend("default", weights_path=str(tmp_path / "absent.pth"))


def test_default_backend_weights_of_another_model_are_named(tmp_path):
    torch.save({"layer.weight": torch.zeros(2)}, tmp_path / "other.pth")
    with pytest.raises(WeightsFileError, match="other.pth is not an EfficientNet-Lite0 checkpoint"):
        make_backend("default", weights_path=str(tmp_path / "other.pth"))


def test_a_state_dict_mismatch_is_one_short_line(tmp_path):
    torch.save({f"layer{i}.weight": torch.zeros(2) for i in range(200)}, tmp_path / "other.pth")
    with pytest.raises(WeightsFileError) as error:
        make_backend("default", weights_path=str(tmp_path / "other.pth"))
    assert "\n" not in str(error.value) and len(str(error.value)) < 450


@pytest.mark.parametrize("name", ["arrays.npz", "model.safetensors"])
def test_a_zip_archive_that_is_no_pytorch_checkpoint_is_named(tmp_path, name):
    np.savez(tmp_path / "arrays.npz", a=np.zeros(3))
    (tmp_path / "model.safetensors").write_bytes((tmp_path / "arrays.npz").read_bytes())
    with pytest.raises(WeightsFileError, match=rf"{name} is a zip archive but not a PyTorch checkpoint"):
        make_backend("default", weights_path=str(tmp_path / name))


def test_clip_weights_path_to_a_text_file_names_the_file(tmp_path):
    if importlib.util.find_spec("open_clip") is None:  # find_spec: importing it takes seconds
        pytest.skip("open_clip is not installed")
    (tmp_path / "notes.txt").write_text("not a checkpoint\n")
    with pytest.raises(
        WeightsFileError, match=r"open_clip weights_path .*notes.txt is not a model checkpoint"
    ):
        make_backend("clip", weights_path=str(tmp_path / "notes.txt"))


@pytest.mark.parametrize(
    ("instruction", "message"),
    [("", "the instruction is empty"), ("open up", "cannot find the object in instruction 'open up'")],
)
def test_an_instruction_without_an_object_is_refused_before_a_model_loads(
    tmp_path, capsys, transfer_inputs, monkeypatch, instruction, message
):
    import ram_drake.perception.features as features

    monkeypatch.setattr(features, "make_backend", lambda *a, **k: pytest.fail("a model was loaded"))
    argv = [*transfer_inputs[:4], instruction, *transfer_inputs[5:], "--out", str(tmp_path / "out")]
    err = failed(argv, capsys)
    assert "--instruction: " + message in err
    if instruction:
        assert "the memory's objects are ['drawer']" in err


def test_transfer_with_a_weights_path_that_is_no_checkpoint_exits_2(tmp_path, capsys, transfer_inputs):
    (tmp_path / "notes.txt").write_text("not a checkpoint\n")
    argv = [*transfer_inputs, "--backend-option", f"weights_path={tmp_path / 'notes.txt'}"]
    err = failed([*argv, "--out", str(tmp_path / "out")], capsys)
    assert "notes.txt is not a model checkpoint" in err
    assert not (tmp_path / "out").exists()


# Numbers: NaN, negative, out of range.


@pytest.mark.parametrize("value", ["nan", "-0.5", "inf"])
def test_transfer_silhouette_weight_must_be_finite_and_non_negative(tmp_path, capsys, transfer_inputs, value):
    argv = [*transfer_inputs, "--silhouette-weight", value, "--out", str(tmp_path / "out")]
    line = refused_by_argparse(argv, capsys)
    assert f"argument --silhouette-weight: expected a finite number >= 0, got '{value}'" in line


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--seed", "-1"],
        ["simulate", "--task", "open the drawer", "--seed", "-1"],
        ["tasks", "show", "open the drawer", "--seed", "-1"],
        ["collect", "MEMORY", "--first-seed", "-1"],
        ["benchmark", "--first-seed", "-1", "--out", "OUT"],
    ],
)
def test_a_negative_seed_names_its_flag(argv, capsys):
    flag = next(item for item in argv if item.endswith("seed"))
    assert f"argument {flag}: expected an integer in [0, 4294967295], got '-1'" in refused_by_argparse(
        argv, capsys
    )


def test_transfer_seed_is_checked_before_the_retrieval(tmp_path, capsys, transfer_inputs):
    line = refused_by_argparse([*transfer_inputs, "--seed", "-1", "--out", str(tmp_path / "out")], capsys)
    assert "argument --seed: expected an integer in [0, 4294967295], got '-1'" in line


@pytest.mark.parametrize("task", [[], ["--task", "open the drawer"]])
@pytest.mark.parametrize("duration", ["-1", "nan", "0"])
def test_simulate_duration_must_be_positive(tmp_path, capsys, task, duration):
    argv = ["simulate", *task, "--duration", duration, "--no-meshcat", "--out", str(tmp_path / "out")]
    line = refused_by_argparse(argv, capsys)
    assert f"argument --duration: expected a finite number > 0, got '{duration}'" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("time_limit", [-1.0, math.nan, 0.0])
def test_an_episode_time_limit_must_be_positive(time_limit):
    with pytest.raises(ValueError, match="time_limit must be a positive number of seconds"):
        run_task_episode("open the drawer", time_limit=time_limit)


@pytest.mark.parametrize("text", ["{simulation_duration: -1}", "{simulation_duration: .nan}"])
def test_a_scenario_duration_must_be_positive(tmp_path, capsys, text):
    err = failed(["simulate", "--scenario-text", text, "--no-meshcat", "--out", str(tmp_path)], capsys)
    assert "--scenario-text: simulation_duration must be a positive number of seconds" in err


def test_a_scenario_file_with_a_bad_duration_is_named(tmp_path):
    (tmp_path / "s.yaml").write_text("Mine:\n  simulation_duration: -2\n")
    with pytest.raises(ScenarioError, match=r"s.yaml \[Mine\]: simulation_duration must be a positive"):
        load_scenario(tmp_path / "s.yaml", "Mine")
    assert load_scenario(tmp_path / "s.yaml", "Mine", "{simulation_duration: 1}").simulation_duration == 1


@pytest.mark.parametrize("period", ["0", "-0.2", "nan"])
def test_collect_record_period_must_be_positive(tmp_path, capsys, period):
    line = refused_by_argparse(["collect", str(tmp_path / "memory"), "--record-period", period], capsys)
    assert f"argument --record-period: expected a finite number > 0, got '{period}'" in line
    assert not (tmp_path / "memory").exists()


def test_add_custom_waypoints_have_an_upper_bound(tmp_path, capsys):
    Image.fromarray(np.zeros((HEIGHT, WIDTH, 3), np.uint8)).save(tmp_path / "photo.png")
    memory = tmp_path / "memory"
    argv = ["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task", "t",
            "--object", "o", "--start", "1,1", "--end", "5,5", "--waypoints"]  # fmt: skip
    line = failed([*argv, "100000"], capsys)
    assert line.startswith("ram-drake memory add-custom: error: --waypoints must be 2 to 100, got 100000")
    assert "--waypoints must be 2 to 100, got 1" in failed([*argv, "1"], capsys)
    assert not memory.exists()
    assert main([*argv, "100"]) == 0


# Scenarios.


def test_malformed_yaml_in_a_scenario_file_names_the_file_and_line(tmp_path, capsys):
    (tmp_path / "bad.yaml").write_text("Default:\n  simulation_duration: [1\n")
    err = failed(["simulate", "--scenario", str(tmp_path / "bad.yaml"), "--no-meshcat"], capsys)
    assert f"{tmp_path / 'bad.yaml'}: line 3, column 1: not valid YAML" in err


def test_malformed_scenario_text_is_named(tmp_path, capsys):
    err = failed(["simulate", "--scenario-text", "{simulation_duration: [1", "--no-meshcat"], capsys)
    assert "--scenario-text: line 1, column 25: not valid YAML" in err
    with pytest.raises(ScenarioError, match="--scenario-text: line 1"):
        load_scenario(scenario_text="{a: b: c}")


def test_a_directory_given_as_scenario_is_said_to_be_one(tmp_path, capsys):
    (tmp_path / "mine.yaml").write_text("Default: {}\n")
    err = failed(["simulate", "--scenario", str(tmp_path), "--no-meshcat"], capsys)
    assert f"scenario file {tmp_path} is a directory: name a YAML file in it (mine.yaml)" in err


# Output directories.


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "--no-meshcat"],
        ["benchmark"],
        "transfer",
    ],
)
def test_out_naming_an_existing_file_is_refused_before_the_run(tmp_path, capsys, transfer_inputs, command):
    (tmp_path / "taken").write_text("a file\n")
    argv = transfer_inputs if command == "transfer" else command
    line = refused_by_argparse([*argv, "--out", str(tmp_path / "taken")], capsys)
    assert f"argument --out: {tmp_path / 'taken'} is an existing file, not a directory" in line
    line = refused_by_argparse([*argv, "--out", str(tmp_path / "taken" / "sub")], capsys)
    assert f"{tmp_path / 'taken'} is an existing file, so nothing can be written under it" in line


def test_diagnose_out_naming_an_existing_file_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "taken").write_text("a file\n")
    argv = ["diagnose", "perception", "--memory", str(tmp_path / "nowhere"), "--out", str(tmp_path / "taken")]
    assert "is an existing file, not a directory" in refused_by_argparse(argv, capsys)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("taken/x.svg", "taken is an existing file, so nothing can be written under it"),
        ("graph.png", "graph.png must end in .svg or .dot"),
        (".", "is a directory: name the file to write"),
    ],
)
def test_diagram_out_that_cannot_be_written_is_refused_before_the_station_is_built(
    tmp_path, capsys, name, message
):
    (tmp_path / "taken").write_text("a file\n")
    assert message in refused_by_argparse(["diagram", "--out", str(tmp_path / name)], capsys)


# Depth images.


def save_npy(path, array, allow_pickle=False):
    with open(path, "wb") as file:
        np.save(file, array, allow_pickle=allow_pickle)


def test_depth_npy_of_objects_or_strings_is_named(tmp_path):
    save_npy(tmp_path / "objects.npy", np.array([[0.5, None]], dtype=object), allow_pickle=True)
    with pytest.raises(GeometryError, match=r"objects.npy is not a readable .npy array \(Object arrays"):
        load_depth_image(str(tmp_path / "objects.npy"))
    save_npy(tmp_path / "strings.npy", np.array([["0.5", "far"]]))
    with pytest.raises(GeometryError, match=r"strings.npy holds <U3 values; a depth .npy holds numbers"):
        load_depth_image(str(tmp_path / "strings.npy"))


def test_depth_npy_with_a_bad_header_is_named(tmp_path):
    save_npy(tmp_path / "depth.npy", np.full((4, 5), 0.8, np.float32))
    data = bytearray((tmp_path / "depth.npy").read_bytes())
    data[12:30] = b"#" * 18  # inside the header's dictionary
    (tmp_path / "depth.npy").write_bytes(bytes(data))
    with pytest.raises(GeometryError, match=r"depth.npy is not a readable .npy array"):
        load_depth_image(str(tmp_path / "depth.npy"))


def test_depth_npy_in_millimetres_is_said_to_be(tmp_path):
    depth = np.full((4, 5), 812.0, np.float32)
    depth[0, 0] = 0.0  # a missing pixel does not count
    save_npy(tmp_path / "depth_mm.npy", depth.astype(np.uint16))
    with pytest.raises(GeometryError, match=r"depth_mm.npy looks like millimetres \(median 812"):
        load_depth_image(str(tmp_path / "depth_mm.npy"))
    save_npy(tmp_path / "depth_m.npy", depth / 1000)
    np.testing.assert_allclose(load_depth_image(str(tmp_path / "depth_m.npy")), depth / 1000)


def test_transfer_depth_errors_name_the_flag(tmp_path, capsys, transfer_inputs):
    save_npy(tmp_path / "depth.npy", np.array([["near"] * WIDTH] * HEIGHT))
    argv = [*transfer_inputs, "--depth", str(tmp_path / "depth.npy"), "--intrinsics", "50,50,19.5,14.5"]
    err = failed([*argv, "--out", str(tmp_path / "out")], capsys)
    assert f"error: --depth: depth image {tmp_path / 'depth.npy'} holds <U4 values" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("click", "message"),
    [("nan,nan", "--click must be 2 comma-separated pixel coordinates u,v, got 'nan,nan'"),
     ("40,10", f"--click 40,10 lies outside the {WIDTH}x{HEIGHT} image")],
)  # fmt: skip
def test_transfer_click_must_be_a_pixel_of_the_image(tmp_path, capsys, transfer_inputs, click, message):
    save_npy(tmp_path / "depth.npy", np.full((HEIGHT, WIDTH), 0.8, dtype=np.float32))
    argv = [*transfer_inputs, "--depth", str(tmp_path / "depth.npy"), "--intrinsics", "50,50,19.5,14.5"]
    err = failed([*argv, "--click", click, "--out", str(tmp_path / "out")], capsys)
    assert message in err and not (tmp_path / "out").exists()


def test_transfer_intrinsics_without_depth_are_refused(tmp_path, capsys, transfer_inputs):
    err = failed(
        [*transfer_inputs, "--intrinsics", "50,50,19.5,14.5", "--out", str(tmp_path / "out")], capsys
    )
    assert "--intrinsics is for lifting --depth" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["diagram", "--depth", "-3"],
        ["perf", "perception", "--width", "0"],
        ["perf", "perception", "--height", "-1"],
    ],
)
def test_sizes_and_depths_must_be_in_range(argv, capsys):
    line = refused_by_argparse(argv, capsys)
    assert f"argument {argv[-2]}: expected an integer >=" in line


def test_collect_into_a_file_is_refused_before_perception_loads(tmp_path, capsys):
    (tmp_path / "memory").write_text("not a memory")
    argv = [
        "collect",
        str(tmp_path / "memory"),
        "--affordance",
        "ram",
        "--perception-memory",
        str(tmp_path / "src"),
    ]
    err = failed(argv, capsys)
    assert f"MEMORY {tmp_path / 'memory'} is a file" in err
