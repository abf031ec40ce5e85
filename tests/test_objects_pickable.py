"""Pickable objects: they rest on the table, and the Panda hand on a flying z carriage lifts them."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import FixedOffsetFrame, PdControllerGains, PrismaticJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ram_drake import panda
from ram_drake.station.hand_sim_driver import HandSimDriverSystem
from ram_drake.station.models import make_parser
from ram_drake.tasks.objects.library import (
    CATEGORIES,
    PICKABLE,
    generate_object,
    pickable_generators,
    sample_parameters,
)
from ram_drake.tasks.objects.sdf_model import Box, Cylinder
from ram_drake.tasks.registry import EVALUATION_INSTANCES, MEMORY_INSTANCES

PLANT_CONFIG = dict(
    time_step=0.005, discrete_contact_approximation="sap", sap_near_rigid_threshold=0.1, contact_model="point"
)
REALISTIC_MASS = {"pot": (0.25, 1.0), "mug": (0.25, 0.5), "bowl": (0.2, 0.6), "bottle": (0.2, 0.6)}  # kg


def add_table(plant):
    parser = make_parser(plant)
    parser.AddModels(url="package://ram_drake_models/table/table.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link"))
    return parser


def grip_hand_pose(description, X_WO: RigidTransform) -> RigidTransform:
    """A top-down hand pose X_WH with the TCP at the grip's centre, the fingers (which move along
    the hand's y axis) closing along the grip's closing_axis."""
    X_WP = X_WO @ description.handle.X_BP()
    close_W = X_WP.rotation() @ np.array(description.handle.closing_axis)
    yaw = np.arctan2(close_W[1], close_W[0]) - np.pi / 2  # hand y (down-facing) maps onto close_W
    R_WH = RotationMatrix(RollPitchYaw(np.pi, 0.0, yaw))
    return RigidTransform(R_WH, X_WP.translation() - R_WH @ np.array([0.0, 0.0, panda.TCP_OFFSET]))


def lift_with_flying_hand(category, seed, tmp_path, yaw=0.4, lift=0.2, force=20.0):
    """Close the hand on the object's grip, raise the hand `lift` m in 1 s, hold 1 s.

    Returns (rise of the object's centre of mass at the end (m), its lowest rise during the hold).
    """
    description = generate_object(category, sample_parameters(category, seed), tmp_path)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(**PLANT_CONFIG), builder)
    parser = add_table(plant)
    obj = parser.AddModels(url=description.file)[0]
    X_WO = RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [0.6, 0.1, 0.0])
    body = plant.GetBodyByName(description.base_body, obj)
    plant.SetDefaultFloatingBaseBodyPose(body, X_WO)

    hand = parser.AddModels(url="package://ram_drake_models/panda/panda_hand.sdf")[0]
    for finger in panda.FINGER_JOINT_NAMES:  # start open, clear of the object
        plant.GetJointByName(finger, hand).set_default_translation(panda.FINGER_TRAVEL)
    flying = plant.AddModelInstance("flying")
    carriage = plant.AddRigidBody("carriage", flying, SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05))
    X_WH = grip_hand_pose(description, X_WO)
    base = plant.AddFrame(FixedOffsetFrame("lift_base", plant.world_frame(), X_WH))
    up_in_base = X_WH.rotation().inverse() @ np.array([0.0, 0.0, 1.0])
    joint = plant.AddJoint(PrismaticJoint("lift", base, carriage.body_frame(), up_in_base))
    plant.AddJointActuator("lift", joint).set_controller_gains(PdControllerGains(p=2e4, d=400))
    plant.WeldFrames(carriage.body_frame(), plant.GetFrameByName("panda_hand", hand))
    plant.Finalize()

    hand_driver = builder.AddSystem(HandSimDriverSystem())
    builder.Connect(plant.get_state_output_port(hand), hand_driver.GetInputPort("state"))
    builder.Connect(hand_driver.GetOutputPort("desired_state"), plant.get_desired_state_input_port(hand))
    width = PiecewisePolynomial.ZeroOrderHold([0.0, 0.2, 10.0], [[panda.HAND_OPENING_MAX, 0.0, 0.0]])
    builder.Connect(
        builder.AddSystem(TrajectorySource(width)).get_output_port(),
        hand_driver.GetInputPort("position_commanded"),
    )
    builder.Connect(
        builder.AddSystem(ConstantVectorSource([force])).get_output_port(),
        hand_driver.GetInputPort("force_limit"),
    )
    z = PiecewisePolynomial.FirstOrderHold([0.0, 0.6, 1.6, 10.0], [[0.0, 0.0, lift, lift]])
    lift_source = builder.AddSystem(TrajectorySource(z, output_derivative_order=1))
    builder.Connect(lift_source.get_output_port(), plant.get_desired_state_input_port(flying))
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    contacts = plant.get_contact_results_output_port().Eval(context)
    hand_bodies = set(plant.GetBodyIndices(hand))
    touching = [
        plant.get_body(info.bodyB_index()).name()
        for info in (contacts.point_pair_contact_info(i) for i in range(contacts.num_point_pair_contacts()))
        if {info.bodyA_index(), info.bodyB_index()} & hand_bodies
    ]
    assert touching == [], f"the open hand at the grip pose already touches {touching}"
    com_start = plant.CalcCenterOfMassPositionInWorld(context, [obj])[2]
    simulator.AdvanceTo(1.6)
    rises = []
    for t in np.arange(1.7, 2.65, 0.1):
        simulator.AdvanceTo(t)
        rises.append(plant.CalcCenterOfMassPositionInWorld(context, [obj])[2] - com_start)
    return rises[-1], min(rises)


@pytest.mark.parametrize("category", PICKABLE)
@pytest.mark.parametrize("seed", [0, 1, 8, 1004])
def test_pickable_object_rests_on_the_table_for_one_second(category, seed, tmp_path):
    description = generate_object(category, sample_parameters(category, seed), tmp_path)
    assert not description.fixed and description.joint is None
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(**PLANT_CONFIG), builder)
    obj = add_table(plant).AddModels(url=description.file)[0]
    X_WO = RigidTransform(RollPitchYaw(0.0, 0.0, 1.0), [0.55, -0.1, 0.0005])
    body = plant.GetBodyByName(description.base_body, obj)
    plant.SetDefaultFloatingBaseBodyPose(body, X_WO)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    simulator.AdvanceTo(1.0)
    X_WB = plant.EvalBodyPoseInWorld(context, body)
    assert np.linalg.norm(X_WB.translation()[:2] - [0.55, -0.1]) < 2e-3
    assert -2e-3 < X_WB.translation()[2] < 1e-3  # on the table top, not in it
    assert X_WB.rotation().col(2) @ [0, 0, 1] > np.cos(np.radians(1))  # upright
    assert np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(context, body).translational()) < 1e-3
    mass = plant.CalcTotalMass(context, [obj])
    low, high = REALISTIC_MASS[category]
    assert low < mass < high


@pytest.mark.parametrize("category", PICKABLE)
@pytest.mark.parametrize("seed", [0, 1])
def test_flying_panda_hand_lifts_each_pickable_object(category, seed, tmp_path):
    final_rise, lowest_rise = lift_with_flying_hand(category, seed, tmp_path)
    assert lowest_rise > 0.12, f"{category} {seed}: rose {lowest_rise:.3f} m at worst during the hold"
    assert final_rise == pytest.approx(0.2, abs=0.06)


@pytest.mark.parametrize("category", PICKABLE)
def test_an_open_hand_lifts_nothing(category, tmp_path):
    final_rise, _ = lift_with_flying_hand(category, 0, tmp_path, force=0.0)  # the fingers never close
    assert abs(final_rise) < 0.01


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_grip_fits_the_panda_hand_along_its_closing_axis(category, tmp_path):
    for seed in (0, 1, 2, 1000, 1001):
        handle = generate_object(category, sample_parameters(category, seed), tmp_path).handle
        axis = np.array(handle.closing_axis)
        assert np.linalg.norm(axis) == pytest.approx(1.0)
        assert abs(axis @ np.array(handle.size)) < 0.06  # the hand opens 0.08 m; leave room to close
        assert max(handle.size) > 0.015  # and there is something to hold


def _lowest_z(part, link_z: float) -> float:
    """The lowest point (m) of a part in the body frame, from its shape and pose alone."""
    R = RotationMatrix(RollPitchYaw(*part.rpy)).matrix()
    z = link_z + part.xyz[2]
    if isinstance(part.shape, Box):
        return z - sum(abs(R[2, i]) * part.shape.size[i] / 2 for i in range(3))
    if isinstance(part.shape, Cylinder):
        cos = abs(R[2, 2])
        return z - cos * part.shape.length / 2 - part.shape.radius * np.sqrt(max(0.0, 1 - cos**2))
    return z - part.shape.radius


@pytest.mark.parametrize("category", PICKABLE)
def test_no_part_of_any_pickable_instance_is_below_its_bottom(category):
    # Memory pot 8's lower handle stubs once reached 1.3 mm below the bottom: it rested on its handles.
    for seed in MEMORY_INSTANCES + EVALUATION_INSTANCES:
        link, _ = pickable_generators[category](sample_parameters(category, seed))
        for part in link.parts:
            low = _lowest_z(part, link.xyz[2])
            assert low >= -1e-9, f"{category} {seed}: {part.name} reaches {low * 1e3:.2f} mm below the table"
