"""Scenario loading in layers, its errors, and the effective-scenario dump."""

from pathlib import Path

import pytest

from ram_drake.station.scenario import (
    Scenario,
    ScenarioError,
    camera_intrinsics,
    camera_pose_in_world,
    load_scenario,
    save_scenario,
)

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"


def test_defaults_need_no_file():
    scenario = load_scenario()
    assert scenario.directives == [] and scenario.cameras == {}
    assert scenario.simulation_duration == Scenario().simulation_duration
    assert scenario.lcm_buses["default"].lcm_url == "memq://null"
    assert scenario.visualization.enable_meshcat_creation is False


def test_layers_override_in_order():
    scenario = load_scenario(DEFAULT_FILE, "Default", "{simulation_duration: 0.25}")
    assert scenario.simulation_duration == 0.25
    assert scenario.cameras["camera0"].width == 640  # from the file
    assert scenario.plant_config.time_step == 0.005  # from the dataclass defaults
    smoke = load_scenario(DEFAULT_FILE, "Smoke")
    assert smoke.cameras["camera0"].width == 160


def test_camera_intrinsics_and_pose_come_from_the_scenario():
    config = load_scenario(DEFAULT_FILE).cameras["camera0"]
    K = camera_intrinsics(config)
    assert (K.width, K.height) == (640, 480)
    assert K.cx == pytest.approx(319.5) and K.fx == pytest.approx(K.fy)
    X_WC = camera_pose_in_world(config)
    assert X_WC[:3, 3] == pytest.approx([-0.2, 0.5, 0.95])
    # The optical axis (+z of C) looks down at the workspace in front of the robot.
    assert X_WC[2, 2] < -0.5 and X_WC[0, 2] > 0.4


@pytest.mark.parametrize(
    "text, field",
    [
        ("{simulation_durration: 1}", "simulation_durration"),
        ("{simulation_duration: abc}", "simulation_duration"),
        ("{cameras: {camera0: {widht: 10}}}", "cameras.camera0.widht"),
        ("{plant_config: {time_step: fast}}", "plant_config.time_step"),
        ("{arm: {gravity: true}}", "arm.gravity"),
    ],
)
def test_bad_field_is_named_with_its_source(text, field):
    with pytest.raises(ScenarioError, match=rf"--scenario-text: field '{field}'"):
        load_scenario(DEFAULT_FILE, "Default", text)


def test_bad_field_in_a_file_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("Mine:\n  hand:\n    default_force_limt: 3\n")
    with pytest.raises(ScenarioError, match=r"bad.yaml \[Mine\]: field 'hand.default_force_limt'"):
        load_scenario(path, "Mine")


def test_missing_file_and_unknown_name():
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario("no/such/file.yaml")
    with pytest.raises(ScenarioError, match=r"no scenario named 'Nope'.*'Default'"):
        load_scenario(DEFAULT_FILE, "Nope")


def test_saved_scenario_loads_back_identically(tmp_path):
    scenario = load_scenario(DEFAULT_FILE, "Default", "{simulation_duration: 5.0}")
    save_scenario(scenario, tmp_path / "scenario.yaml")
    again = load_scenario(tmp_path / "scenario.yaml", "Default")
    assert again.simulation_duration == 5.0
    assert again.cameras["camera0"].X_PB.translation.tolist() == [-0.2, 0.5, 0.95]
    assert len(again.directives) == len(scenario.directives)
