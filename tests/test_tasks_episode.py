"""Episodes: deterministic draws, poses and initial states, success predicates on constructed states,
robot-limit failures, and the episode's objects inside the real station."""

import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ram_drake import panda
from ram_drake.station.models import make_parser
from ram_drake.station.scenario import JointFriction, load_scenario
from ram_drake.station.station import ARM_INSTANCE, HAND_INSTANCE, MakeStation
from ram_drake.tasks.objects.library import PICKABLE
from ram_drake.tasks.registry import TASKS, TaskError, get_task

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
PLANT_CONFIG = dict(
    time_step=0.005, discrete_contact_approximation="sap", sap_near_rigid_threshold=0.1, contact_model="point"
)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("objects")


def episode_plant(episode, with_robot=False):
    """A plant with the table (and with_robot: the Panda) plus the episode's objects."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(**PLANT_CONFIG), builder)
    parser = make_parser(plant)
    directives = list(load_scenario(DEFAULT_FILE, "Default").directives) if with_robot else []
    ProcessModelDirectives(ModelDirectives(directives=directives + episode.directives), plant, parser)
    if not with_robot:
        parser.AddModels(url="package://ram_drake_models/table/table.sdf")
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link"))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return diagram, plant, plant.GetMyContextFromRoot(context)


def set_dof(plant, context, episode, value):
    joint = plant.GetJointByName(
        episode.target.joint.name, plant.GetModelInstanceByName(episode.target.model_instance)
    )
    q = plant.GetPositions(context)
    q[joint.position_start()] = value
    plant.SetPositions(context, q)


@pytest.mark.parametrize("name", ["open the drawer", "close the cabinet", "pickup the mug"])
def test_episodes_are_deterministic_per_task_seed_and_split(name, cache_dir):
    task = get_task(name)
    first, again = task.make_episode(5, cache_dir=cache_dir), task.make_episode(5, cache_dir=cache_dir)
    assert first.to_dict() == again.to_dict()
    others = [task.make_episode(s, cache_dir=cache_dir).to_dict() for s in (6, 7)]
    assert all(other != first.to_dict() for other in others)
    memory = task.make_episode(5, split="memory", cache_dir=cache_dir)
    assert memory.instance_seed in task.instances("memory") and first.instance_seed in task.instances(
        "evaluation"
    )


@pytest.mark.parametrize("name", list(TASKS))
def test_poses_and_initial_states_follow_the_task_definition(name, cache_dir):
    task = get_task(name)
    for seed in range(3):
        episode = task.make_episode(seed, cache_dir=cache_dir)
        p = episode.target.X_WO.translation()
        assert task.pose_range.x[0] <= p[0] <= task.pose_range.x[1]
        assert task.pose_range.y[0] <= p[1] <= task.pose_range.y[1]
        yaw = math.degrees(
            math.atan2(
                episode.target.X_WO.rotation().matrix()[1, 0], episode.target.X_WO.rotation().matrix()[0, 0]
            )
        )
        assert task.pose_range.yaw_deg[0] - 1e-9 <= yaw <= task.pose_range.yaw_deg[1] + 1e-9
        joint = episode.target.joint
        if task.kind == "open":
            assert episode.initial_dof == joint.lower
        elif task.kind == "close":
            fraction = (episode.initial_dof - joint.lower) / joint.range
            assert 0.5 <= fraction <= 0.9
        else:
            assert episode.initial_dof is None and joint is None
            assert 2 <= len(episode.distractors) <= 3
            categories = [d.category for d in episode.distractors]
            assert len(set(categories)) == len(categories) and task.category not in categories
            assert set(categories) <= set(PICKABLE)
            centres = [(o.X_WO.translation()[:2], o.description.footprint_radius) for o in episode.objects]
            for i, (a, ra) in enumerate(centres):
                for b, rb in centres[i + 1 :]:
                    assert np.linalg.norm(a - b) > ra + rb  # footprints never overlap


@pytest.mark.parametrize(
    "name", ["open the drawer", "open the cabinet", "open the trashcan", "close the microwave"]
)
def test_articulated_success_predicate_on_constructed_states(name, cache_dir):
    episode = get_task(name).make_episode(1, cache_dir=cache_dir)
    joint = episode.target.joint
    predicate = episode.success_predicate()
    if name == "open the drawer":
        assert predicate.limit == pytest.approx(min(0.15, 0.75 * joint.range))
    elif name == "open the trashcan":
        assert predicate.limit == pytest.approx(math.radians(30))
    elif name == "open the cabinet":
        assert predicate.limit == pytest.approx(math.radians(45))
    else:
        assert predicate.limit == pytest.approx(0.05 * joint.range) and not predicate.at_least
    _, plant, context = episode_plant(episode)
    margin = 0.01 * joint.range
    passing, failing = (predicate.limit + margin, predicate.limit - margin)
    if not predicate.at_least:
        passing, failing = failing, passing
    for value, expected in ((failing, False), (passing, True)):
        monitor = episode.make_success_monitor()
        set_dof(plant, context, episode, value)
        assert monitor.update(0.0, plant, context) is expected
        assert monitor.dof_value == pytest.approx(value)
        assert monitor.summary().success is expected


def test_any_drawer_of_a_chest_opens_it_but_only_the_open_one_closes_it(cache_dir):
    task = get_task("open the drawer")
    seed = next(s for s in range(20) if task.make_episode(s, cache_dir=cache_dir).target.alternatives)
    episode = task.make_episode(seed, cache_dir=cache_dir)
    targets = episode.acceptable_targets()
    assert targets[0].joint == episode.target.joint and len(targets) == 1 + len(episode.target.alternatives)
    names = {target.joint.name for target in targets}
    assert len(names) == episode.target.description.parameters["num_drawers"]
    # Every drawer resists with the same Coulomb friction (no drawer is easier to pull than the target).
    assert {joint for _, joint, _ in episode.joint_frictions()} == names
    _, plant, context = episode_plant(episode)
    instance = plant.GetModelInstanceByName(episode.target.model_instance)
    other = targets[1].joint.name
    q = plant.GetPositions(context)
    q[plant.GetJointByName(other, instance).position_start()] = episode.success_predicate().limit + 0.01
    plant.SetPositions(context, q)
    monitor = episode.make_success_monitor()
    assert monitor.update(0.0, plant, context)
    assert monitor.summary().joint == other
    # A drawer pulled out is not "the drawer closed": Close tasks judge the drawer that starts open.
    close = get_task("close the drawer").make_episode(seed, cache_dir=cache_dir)
    assert close.acceptable_targets() == [close.acceptable_targets()[0]]


def test_pickup_success_needs_the_lift_held_for_one_second(cache_dir):
    episode = get_task("pickup the bowl").make_episode(2, cache_dir=cache_dir)
    _, plant, context = episode_plant(episode)
    episode.set_initial_state(plant, context)
    body = plant.GetBodyByName(
        episode.target.description.base_body, plant.GetModelInstanceByName(episode.target.model_instance)
    )

    def run(heights):
        monitor = episode.make_success_monitor()
        for i, height in enumerate(heights):
            lifted = RigidTransform(
                episode.target.X_WO.rotation(), episode.target.X_WO.translation() + [0, 0, height]
            )
            plant.SetFreeBodyPose(context, body, lifted)
            monitor.update(0.1 * i, plant, context)
        return monitor

    held = run([0.0] + [0.12] * 12)  # lifted from t = 0.1 s to 1.2 s
    assert held.success and held.success_time == pytest.approx(1.1)
    assert held.dof_value == pytest.approx(0.12)
    assert not run([0.0] + [0.12] * 8).success  # only 0.7 s
    assert not run([0.0] + [0.08] * 15).success  # not high enough
    assert not run([0.0] + [0.12] * 6 + [0.0] + [0.12] * 6).success  # dropped in between


def test_breaking_a_robot_limit_fails_the_episode(cache_dir):
    episode = get_task("open the drawer").make_episode(0, cache_dir=cache_dir)
    _, plant, context = episode_plant(episode, with_robot=True)
    arm = plant.GetModelInstanceByName("panda")
    monitor = episode.make_success_monitor()
    monitor.update(0.0, plant, context, arm_torque=np.zeros(7))
    assert not monitor.failed
    too_much = np.zeros(7)
    too_much[4] = panda.TAU_MAX[4] + 1.0
    monitor.update(0.1, plant, context, arm_torque=too_much)
    assert monitor.failed and "panda_joint5" in monitor.failure_reason
    bent = episode.make_success_monitor()
    q = panda.Q_HOME.copy()
    q[3] = panda.Q_MAX[3] + 0.1
    plant.SetPositions(context, arm, q)
    bent.update(0.0, plant, context)
    set_dof(plant, context, episode, episode.target.joint.upper)  # a success after the failure does not count
    bent.update(0.1, plant, context)
    assert bent.failed and not bent.success and "panda_joint4" in bent.failure_reason


@pytest.mark.parametrize(
    "name",
    [
        "close the drawer",
        "close the cabinet",
        "close the microwave",
        "open the refrigerator",
        "open the dishwasher",
        "pickup the pot",
    ],
)
def test_episode_objects_load_into_the_station_clear_of_the_robot(name, cache_dir):
    for seed in range(2):
        episode = get_task(name).make_episode(seed, cache_dir=cache_dir)
        scenario = load_scenario(DEFAULT_FILE, "Default", "{cameras: {}}")
        scenario.directives = scenario.directives + episode.directives
        scenario.joint_frictions = [JointFriction(*triple) for triple in episode.joint_frictions()]
        station = MakeStation(scenario)
        context = station.CreateDefaultContext()
        station.GetInputPort("panda.torque_commanded").FixValue(context, np.zeros(7))
        station.GetInputPort("hand.position_commanded").FixValue(context, [panda.HAND_OPENING_MAX])
        station.GetInputPort("hand.force_limit").FixValue(context, [20.0])
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyContextFromRoot(context)
        episode.set_initial_state(plant, plant_context)
        if name == "open the dishwasher":  # its door folds down towards the robot: fully open
            set_dof(plant, plant_context, episode, episode.target.joint.upper)
        monitor = episode.make_success_monitor()
        monitor.update(0.0, plant, plant_context)
        start = monitor.dof_value
        Simulator(station, context).AdvanceTo(0.5)
        contacts = plant.get_contact_results_output_port().Eval(plant_context)
        robot = {  # every body of the arm and the hand, both fingers included
            index
            for instance in (ARM_INSTANCE, HAND_INSTANCE)
            for index in plant.GetBodyIndices(plant.GetModelInstanceByName(instance))
        }
        touching = [
            (plant.get_body(info.bodyA_index()).name(), plant.get_body(info.bodyB_index()).name())
            for info in (
                contacts.point_pair_contact_info(i) for i in range(contacts.num_point_pair_contacts())
            )
            if {info.bodyA_index(), info.bodyB_index()} & robot
        ]
        assert touching == [], f"{name} seed {seed}: the robot touches {touching}"
        monitor.update(0.5, plant, plant_context)
        # nothing moves by itself (beyond the creep of the regularised friction under a load)
        assert monitor.dof_value == pytest.approx(start, abs=0.02)
        assert monitor.success == (name == "open the dishwasher") and not monitor.failed


def test_friction_triples_and_missing_splits(cache_dir):
    episode = get_task("open the microwave").make_episode(0, cache_dir=cache_dir)
    [(instance, joint, friction)] = episode.joint_frictions()
    assert (instance, joint) == ("microwave", "door_hinge") and friction > 0
    with pytest.raises(TaskError, match="unknown split"):
        get_task("open the microwave").make_episode(0, split="train", cache_dir=cache_dir)


@pytest.mark.parametrize("name", list(TASKS))
def test_camera0_sees_the_target_and_its_handle(name, cache_dir):
    from ram_drake.geometry import project_points
    from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world

    episode = get_task(name).make_episode(0, cache_dir=cache_dir)
    scenario = load_scenario(DEFAULT_FILE, "Default", "{cameras: {camera0: {width: 320, height: 240}}}")
    scenario.directives = scenario.directives + episode.directives
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    episode.set_initial_state(plant, plant.GetMyContextFromRoot(context))
    label = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    instance = plant.GetModelInstanceByName(episode.target.model_instance)
    target_labels = [int(b) for b in plant.GetBodyIndices(instance)]
    smallest = 0.003 if episode.task.kind == "pickup" else 0.05  # fraction of the image's pixels
    assert np.isin(label, target_labels).mean() > smallest, (
        f"{name}: the target fills too little of the image"
    )
    handle_body = plant.GetBodyByName(episode.target.handle.body, instance)
    assert (label == int(handle_body.index())).any()
    config = scenario.cameras["camera0"]
    p_WH = episode.target.handle_pose_in_world(episode.initial_dof or 0.0).translation()
    X_CW = np.linalg.inv(camera_pose_in_world(config))
    p_CH = X_CW[:3, :3] @ p_WH + X_CW[:3, 3]
    ((u, v),) = project_points(camera_intrinsics(config), p_CH[None, :])
    assert 0 <= u < 320 and 0 <= v < 240, f"{name}: the handle projects to ({u:.0f}, {v:.0f})"


SHOULDER_W = np.array([0.0, 0.0, 0.333])  # m, the Panda's second joint, on the table's origin
REACH = 0.8  # m from the shoulder: inside the TCP's ~0.85 m reach with room for the wrist


@pytest.mark.parametrize("name", list(TASKS))
def test_handles_stay_within_the_pandas_reach_from_start_to_success(name, cache_dir):
    task = get_task(name)
    for seed in range(5):
        episode = task.make_episode(seed, cache_dir=cache_dir)
        start = episode.initial_dof or 0.0
        goal = start if task.kind == "pickup" else episode.success_predicate().limit
        for q in (start, goal):
            distance = np.linalg.norm(episode.target.handle_pose_in_world(q).translation() - SHOULDER_W)
            assert 0.25 < distance < REACH, (
                f"{name} seed {seed}: handle {distance:.2f} m from the shoulder at {q:.2f}"
            )
