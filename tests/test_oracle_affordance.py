"""The oracle affordance's contacts, without a simulation: grasp the handle to open, push to close
(a door halfway between hinge and handle along its arc, a drawer beside its handle)."""

from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant

from ram_drake.evaluation.episode import oracle_target
from ram_drake.station.models import make_parser
from ram_drake.station.scenario import load_scenario
from ram_drake.systems.oracle import OracleAffordanceSystem
from ram_drake.tasks.registry import TASKS

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"


def oracle_affordance(task: str, seed: int, cache_dir):
    episode = TASKS[task].make_episode(seed, cache_dir=cache_dir)
    directives = load_scenario(DEFAULT_FILE, "Default").directives + episode.directives
    plant = MultibodyPlant(time_step=0.0)
    ProcessModelDirectives(ModelDirectives(directives=directives), plant, make_parser(plant))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    episode.set_initial_state(plant, context)
    oracle = OracleAffordanceSystem(plant, oracle_target(episode))
    affordance = oracle.affordance(plant.get_body_poses_output_port().Eval(context))
    return episode, affordance, episode.handle_pose(plant, context)


def radius(p_W: np.ndarray, axis_W: np.ndarray, origin_W: np.ndarray) -> np.ndarray:
    """The vector from the hinge line to p_W, perpendicular to it."""
    r = p_W - origin_W
    return r - (r @ axis_W) * axis_W


def test_a_door_is_pushed_halfway_to_its_handle_along_its_closing_arc(tmp_path):
    for seed in range(3):
        episode, affordance, X_WH = oracle_affordance("close the cabinet", seed, tmp_path)
        assert affordance.contact == "push"
        axis, origin = episode.target.joint_axis_W, episode.target.joint_origin_W
        r_contact, r_handle = (radius(p, axis, origin) for p in (affordance.p_WC, X_WH[:3, 3]))
        assert np.allclose(r_contact, 0.5 * r_handle, atol=1e-9)  # on the line hinge -> handle
        opening = np.cross(axis, r_contact)
        assert np.isclose(affordance.direction_W @ (opening / np.linalg.norm(opening)), -1.0)


def test_a_drawer_is_pushed_beside_its_handle_straight_in(tmp_path):
    for seed in range(3):
        episode, affordance, X_WH = oracle_affordance("close the drawer", seed, tmp_path)
        assert affordance.contact == "push"
        assert np.allclose(affordance.direction_W, -episode.target.joint_axis_W)
        offset = affordance.p_WC - X_WH[:3, 3]
        assert abs(offset @ affordance.direction_W) < 1e-9 and abs(offset[2]) < 1e-9
        half_extent = np.abs(offset / np.linalg.norm(offset) @ X_WH[:3, :3]) @ episode.target.handle.size / 2
        assert np.isclose(np.linalg.norm(offset), half_extent + 0.07)
        # Beside the handle on the side nearer the robot's base.
        assert np.linalg.norm(affordance.p_WC[:2]) < np.linalg.norm((X_WH[:3, 3] - offset)[:2])


def test_opening_grasps_the_handle_and_pulls_it_open(tmp_path):
    episode, affordance, X_WH = oracle_affordance("open the drawer", 0, tmp_path)
    assert affordance.contact == "grasp"
    assert np.allclose(affordance.p_WC, X_WH[:3, 3])
    assert np.allclose(affordance.direction_W, episode.target.joint_axis_W)
