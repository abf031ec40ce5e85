"""Articulated objects: they parse, stay put, move through their range under applied forces, and
opening one by pulling its handle is what the task's success predicate calls success."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from ram_drake.station.joint_friction import add_joint_friction
from ram_drake.station.models import make_parser
from ram_drake.station.scenario import JointFriction
from ram_drake.tasks.objects.library import ARTICULATED, generate_object, sample_parameters
from ram_drake.tasks.objects.spec import ObjectDescription, ObjectSpec, ObjectSpecError
from ram_drake.tasks.registry import get_task

PLANT_CONFIG = dict(
    time_step=0.005, discrete_contact_approximation="sap", sap_near_rigid_threshold=0.1, contact_model="point"
)
SEEDS = [0, 1, 1003]
LIMIT_TOLERANCE = 0.01  # m or rad


def object_plant(description, X_WO, generalized_force=None, with_friction=False):
    """Table + one welded object; a constant generalized force on the object's DoF if given."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(**PLANT_CONFIG), builder)
    parser = make_parser(plant)
    parser.AddModels(url="package://ram_drake_models/table/table.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link"))
    instance = parser.AddModels(url=description.file)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(description.base_body, instance), X_WO)
    plant.Finalize()
    joint = plant.GetJointByName(description.joint.name, instance)
    if with_friction:
        add_joint_friction(
            builder,
            plant,
            [JointFriction(plant.GetModelInstanceName(instance), joint.name(), description.joint.friction)],
        )
    elif generalized_force is not None:
        tau = np.zeros(plant.num_velocities())
        tau[joint.velocity_start()] = generalized_force
        source = builder.AddSystem(ConstantVectorSource(tau))
        builder.Connect(source.get_output_port(), plant.get_applied_generalized_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return simulator, plant, plant.GetMyContextFromRoot(simulator.get_mutable_context()), joint


def gravity_bound(description, X_WO) -> float:
    """The largest gravity torque (or force) on the DoF over its range, N m or N."""
    _, plant, context, joint = object_plant(description, X_WO)
    bound = 0.0
    for q in np.linspace(description.joint.lower, description.joint.upper, 7):
        positions = plant.GetPositions(context)
        positions[joint.position_start()] = q
        plant.SetPositions(context, positions)
        bound = max(bound, abs(plant.CalcGravityGeneralizedForces(context)[joint.velocity_start()]))
    return bound


@pytest.mark.parametrize("category", ARTICULATED)
@pytest.mark.parametrize("seed", SEEDS)
def test_articulated_object_rests_closed_for_one_second(category, seed, tmp_path):
    description = generate_object(category, sample_parameters(category, seed), tmp_path)
    assert description.fixed and description.joint is not None
    X_WO = RigidTransform(RollPitchYaw(0, 0, 0.3), [0.6, 0.05, 0.0])
    simulator, plant, context, joint = object_plant(description, X_WO)
    simulator.AdvanceTo(1.0)
    q = joint.GetOnePosition(context)
    assert abs(q - description.joint.lower) < 0.01, f"{category} drifted to {q}"
    assert np.all(np.isfinite(plant.GetPositions(context)))


@pytest.mark.parametrize("category", ARTICULATED)
@pytest.mark.parametrize("seed", SEEDS)
def test_applied_force_opens_and_closes_the_joint_through_its_range(category, seed, tmp_path):
    description = generate_object(category, sample_parameters(category, seed), tmp_path)
    spec = description.joint
    X_WO = RigidTransform(RollPitchYaw(0, 0, -0.2), [0.6, 0.0, 0.0])
    push = (15.0 if spec.type == "prismatic" else 3.0) + 1.5 * gravity_bound(description, X_WO)
    simulator, plant, context, joint = object_plant(description, X_WO, generalized_force=push)
    simulator.AdvanceTo(2.0)
    q_open = joint.GetOnePosition(context)
    assert spec.lower + 0.95 * spec.range <= q_open <= spec.upper + LIMIT_TOLERANCE

    simulator, plant, context, joint = object_plant(description, X_WO, generalized_force=-push)
    positions = plant.GetPositions(context)
    positions[joint.position_start()] = spec.upper
    plant.SetPositions(context, positions)
    simulator.AdvanceTo(2.0)
    q_closed = joint.GetOnePosition(context)
    assert spec.lower - LIMIT_TOLERANCE <= q_closed <= spec.lower + 0.05 * spec.range


@pytest.mark.parametrize("category", ARTICULATED)
def test_generated_joint_matches_its_description(category, tmp_path):
    description = generate_object(category, sample_parameters(category, 2), tmp_path)
    _, plant, context, joint = object_plant(description, RigidTransform())  # frame O = world
    assert joint.type_name() == description.joint.type
    # the SDF carries 6 decimals
    assert joint.position_lower_limits()[0] == pytest.approx(description.joint.lower, abs=1e-6)
    assert joint.position_upper_limits()[0] == pytest.approx(description.joint.upper, abs=1e-6)
    assert joint.default_damping() == pytest.approx(description.joint.damping, abs=1e-6)
    # signed, in O: positive motion opens (comparing absolute values would hide a flipped axis)
    axis_F = joint.revolute_axis() if joint.type_name() == "revolute" else joint.translation_axis()
    axis_W = joint.frame_on_parent().CalcPoseInWorld(context).rotation() @ axis_F
    assert axis_W == pytest.approx(np.array(description.joint.axis_O), abs=1e-9)
    handle_body = plant.GetBodyByName(description.handle.body)
    assert handle_body is joint.child_body()


def test_the_other_drawers_are_described_as_alternatives_and_survive_a_round_trip(tmp_path):
    seed = next(s for s in range(20) if sample_parameters("drawer", s)["num_drawers"] > 1)
    description = generate_object("drawer", sample_parameters("drawer", seed), tmp_path)
    _, plant, _, _ = object_plant(description, RigidTransform())
    assert len(description.alternatives) == description.parameters["num_drawers"] - 1
    for alternative in description.alternatives:
        joint = plant.GetJointByName(alternative.joint.name)
        assert joint.child_body() is plant.GetBodyByName(alternative.handle.body)
        assert joint.position_upper_limits()[0] == pytest.approx(description.joint.upper, abs=1e-6)
        assert alternative.joint.friction == description.joint.friction > 0
    loaded = ObjectDescription.from_dict(description.to_dict())
    assert (loaded.joint, loaded.handle, loaded.alternatives) == (
        description.joint,
        description.handle,
        description.alternatives,
    )
    bad = description.to_dict()
    bad["alternatives"][0]["joint"]["upper"] *= 2
    with pytest.raises(ObjectSpecError, match=r"alternatives\[0\].joint: an alternative needs"):
        ObjectDescription.from_dict(bad)


def pull_handle(episode, tmp_path, force, duration):
    """Simulate the episode's objects on the table while a constant world force pulls the handle's
    grip centre; return the success monitor."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(**PLANT_CONFIG), builder)
    parser = make_parser(plant)
    parser.AddModels(url="package://ram_drake_models/table/table.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link"))
    ProcessModelDirectives(ModelDirectives(directives=episode.directives), plant, parser)
    plant.Finalize()
    target = episode.target
    body = plant.GetBodyByName(target.handle.body, plant.GetModelInstanceByName(target.model_instance))
    pull = ExternallyAppliedSpatialForce()
    pull.body_index = body.index()
    pull.p_BoBq_B = np.array(target.handle.translation)
    pull.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(force, dtype=float))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make([pull])))
    builder.Connect(source.get_output_port(), plant.get_applied_spatial_force_input_port())
    simulator = Simulator(builder.Build())
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    episode.set_initial_state(plant, context)
    monitor = episode.make_success_monitor()
    for t in np.arange(0.0, duration + 1e-9, 0.05):
        simulator.AdvanceTo(t)
        monitor.update(t, plant, context)
    return monitor


@pytest.mark.parametrize("task_name", ["open the drawer", "open the cabinet", "open the refrigerator"])
def test_pulling_the_handle_opens_to_success_and_a_weak_pull_does_not(task_name, tmp_path):
    episode = get_task(task_name).make_episode(seed=2, cache_dir=tmp_path)
    target = episode.target
    X_WH = target.handle_pose_in_world(0.0)
    if target.joint.type == "prismatic":
        direction = target.joint_axis_W
    else:  # the handle's motion when the door starts to open: axis x (handle - hinge)
        direction = np.cross(target.joint_axis_W, X_WH.translation() - target.joint_origin_W)
        direction /= np.linalg.norm(direction)
    strong = pull_handle(episode, tmp_path, 20.0 * direction, 2.0)
    assert strong.success and not strong.failed, strong.summary()
    weak = pull_handle(episode, tmp_path, 0.05 * direction, 2.0)
    assert not weak.success, weak.summary()


def test_coulomb_friction_holds_below_its_force_and_slides_above(tmp_path):
    description = generate_object("drawer", sample_parameters("drawer", 4), tmp_path)
    friction = description.joint.friction
    for scale, should_move in ((0.5, False), (3.0, True)):
        simulator, plant, context, joint = object_plant(description, RigidTransform(), with_friction=True)
        # a constant pull on the drawer's handle body, through the spatial force port
        body = joint.child_body()
        pull = ExternallyAppliedSpatialForce()
        pull.body_index = body.index()
        pull.F_Bq_W = SpatialForce(np.zeros(3), np.array([-scale * friction, 0.0, 0.0]))
        plant.get_applied_spatial_force_input_port().FixValue(context, [pull])
        simulator.AdvanceTo(1.0)
        moved = joint.GetOnePosition(context)
        assert (moved > 0.05) == should_move, f"pull {scale} x friction moved the drawer {moved:.4f} m"


@pytest.mark.parametrize("seed", [0, 1, 1002])
def test_dishwasher_door_stays_where_it_is_left(seed, tmp_path):
    # Its counterbalance spring carries most of the door's weight; hinge friction holds the rest.
    description = generate_object("dishwasher", sample_parameters("dishwasher", seed), tmp_path)
    for angle in (0.3, 0.8, 1.3):
        simulator, plant, context, joint = object_plant(description, RigidTransform(), with_friction=True)
        q = plant.GetPositions(context)
        q[joint.position_start()] = angle
        plant.SetPositions(context, q)
        simulator.AdvanceTo(1.0)
        assert joint.GetOnePosition(context) == pytest.approx(angle, abs=0.03)


@pytest.mark.parametrize("category", ARTICULATED)
def test_the_described_handle_pose_matches_the_simulated_one(category, tmp_path):
    description = generate_object(category, sample_parameters(category, 5), tmp_path)
    X_WO = RigidTransform(RollPitchYaw(0, 0, 0.25), [0.6, -0.05, 0.0])
    spec = ObjectSpec(category, description, X_WO)
    _, plant, context, joint = object_plant(description, X_WO)
    body = plant.GetBodyByName(description.handle.body)
    for q in (description.joint.lower, 0.5 * description.joint.upper, description.joint.upper):
        positions = plant.GetPositions(context)
        positions[joint.position_start()] = q
        plant.SetPositions(context, positions)
        X_WP = plant.EvalBodyPoseInWorld(context, body) @ description.handle.X_BP()
        assert spec.handle_pose_in_world(q).IsNearlyEqualTo(X_WP, 1e-9)
    axis_W = (
        X_WO.rotation()
        @ joint.frame_on_parent().CalcPoseInBodyFrame(context).rotation()
        @ (joint.revolute_axis() if description.joint.type == "revolute" else joint.translation_axis())
    )
    assert spec.joint_axis_W == pytest.approx(axis_W)
