"""What camera0 sees at the start of an episode, with the arm in its home pose: the handle (or
graspable part) of every Open and Pickup task's target is in view and not occluded."""

from pathlib import Path

import pytest

from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world, load_scenario
from ram_drake.station.station import MakeStation
from ram_drake.tasks.part_mask import part_mask
from ram_drake.tasks.registry import TASKS

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
SMALL_CAMERA = "{cameras: {camera0: {width: 320, height: 240}}}"


@pytest.mark.parametrize("name", [name for name, task in TASKS.items() if task.kind != "close"])
def test_the_handle_is_visible_at_the_start(name, tmp_path):
    for seed in range(3):
        episode = TASKS[name].make_episode(seed, cache_dir=tmp_path)
        scenario = load_scenario(DEFAULT_FILE, "Default", SMALL_CAMERA)
        scenario.directives = scenario.directives + episode.directives
        station = MakeStation(scenario)
        context = station.CreateDefaultContext()
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyContextFromRoot(context)
        episode.set_initial_state(plant, plant_context)
        config = scenario.cameras["camera0"]
        depth = station.GetOutputPort("camera0.depth_image").Eval(context).data[:, :, 0]
        mask = part_mask(
            episode.handle_pose(plant, plant_context),
            episode.target.handle.size,
            camera_intrinsics(config),
            camera_pose_in_world(config),
            depth,
        )
        assert mask.sum() >= 8, f"{name} seed {seed}: only {mask.sum()} handle pixels are visible"
