"""What camera0 sees when perception runs: with the arm in the sequencer's perception posture, no
robot pixel lies on or beside (within 3 px of) the target object's mask, for every built-in task
(objects in their initial state: doors of Close tasks open). From the home pose the arm does
overlap objects, so the check is not vacuous."""

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from ram_drake import panda
from ram_drake.control.sequencing import PERCEPTION_POSTURE
from ram_drake.evaluation.episode import instance_labels
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeStation
from ram_drake.tasks.registry import TASKS

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
NEAR_PX = 3


def robot_pixels_near_the_object(task: str, seed: int, q_arm: np.ndarray, cache_dir) -> int:
    episode = TASKS[task].make_episode(seed, cache_dir=cache_dir)
    scenario = load_scenario(DEFAULT_FILE, "Default")
    scenario.directives = scenario.directives + episode.directives
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    episode.set_initial_state(plant, plant_context)
    plant.SetPositions(plant_context, plant.GetModelInstanceByName("panda"), q_arm)
    label = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    target = np.isin(label, instance_labels(plant, episode.target.model_instance))
    robot = np.isin(label, instance_labels(plant, "panda") + instance_labels(plant, "hand"))
    assert target.sum() > 1000, f"{task} seed {seed}: the object is hardly in view"
    return int((binary_dilation(target, iterations=NEAR_PX) & robot).sum())


@pytest.mark.parametrize("task", sorted(TASKS))
def test_the_arm_is_out_of_the_view_of_the_object_when_perceiving(task, tmp_path):
    for seed in (0, 1):
        near = robot_pixels_near_the_object(task, seed, np.array(PERCEPTION_POSTURE), tmp_path)
        assert near == 0, f"{task} seed {seed}: {near} robot pixels on or beside the object"


def test_from_the_home_pose_the_arm_hides_part_of_an_open_door(tmp_path):
    assert robot_pixels_near_the_object("close the cabinet", 0, panda.Q_HOME, tmp_path) > 100
