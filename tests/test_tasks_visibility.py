"""What camera0 sees when RAM perceives, with the arm in its perception posture (where it waits
while the camera looks): the handle (or graspable part) of every Open and Pickup task's target is in
view and not occluded."""

from pathlib import Path

import numpy as np
import pytest

from ram_drake.control.sequencing import PERCEPTION_POSTURE
from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world, load_scenario
from ram_drake.station.station import MakeStation
from ram_drake.tasks.part_mask import part_mask
from ram_drake.tasks.registry import TASKS

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
SMALL_CAMERA = "{cameras: {camera0: {width: 320, height: 240}}}"


@pytest.mark.parametrize("name", [name for name, task in TASKS.items() if task.kind != "close"])
def test_the_handle_is_visible_when_perceiving(name, tmp_path):
    for seed in range(3):
        episode = TASKS[name].make_episode(seed, cache_dir=tmp_path)
        scenario = load_scenario(DEFAULT_FILE, "Default", SMALL_CAMERA)
        scenario.directives = scenario.directives + episode.directives
        station = MakeStation(scenario)
        context = station.CreateDefaultContext()
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyContextFromRoot(context)
        episode.set_initial_state(plant, plant_context)
        plant.SetPositions(plant_context, plant.GetModelInstanceByName("panda"), np.array(PERCEPTION_POSTURE))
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
