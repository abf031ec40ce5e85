"""The Panda model in models/ against the DH table, the limit tables and the identified dynamics."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from ram_drake import panda
from ram_drake.station.models import make_parser, models_dir


@pytest.fixture(scope="module")
def arm_plant():
    plant = MultibodyPlant(time_step=0.0)
    parser = make_parser(plant)
    parser.AddModels(url="package://ram_drake_models/panda/panda_arm.sdf")
    parser.AddModels(url="package://ram_drake_models/panda/panda_hand.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    from pydrake.math import RigidTransform, RotationMatrix

    X_7H = RigidTransform(RotationMatrix.MakeZRotation(panda.HAND_YAW), [0, 0, panda.FLANGE_D])
    plant.WeldFrames(plant.GetFrameByName("panda_link7"), plant.GetFrameByName("panda_hand"), X_7H)
    plant.Finalize()
    return plant


def test_forward_kinematics_matches_the_dh_table(arm_plant):
    context = arm_plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(panda.Q_MIN, panda.Q_MAX)
        arm_plant.SetPositions(context, np.concatenate([q, [0.02, 0.02]]))
        expected = panda.forward_kinematics_dh(q)
        frames = [f"panda_link{i}" for i in range(1, 8)] + ["panda_tcp"]
        for frame, X_expected in zip(frames, expected[:7] + expected[8:], strict=True):
            X = arm_plant.GetFrameByName(frame).CalcPoseInWorld(context).GetAsMatrix4()
            assert np.linalg.norm(X[:3, 3] - X_expected[:3, 3]) < 1e-3, frame
            assert np.allclose(X[:3, :3], X_expected[:3, :3], atol=1e-6), frame


def test_arm_capsules_are_the_models_link_collision_capsules():
    from pydrake.geometry import Capsule, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    plant, scene_graph = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
    make_parser(plant).AddModels(url="package://ram_drake_models/panda/panda_arm.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    context = plant.CreateDefaultContext()
    q = np.random.default_rng(3).uniform(panda.Q_MIN, panda.Q_MAX)
    plant.SetPositions(context, q)
    from_model = []
    for body in (plant.GetBodyByName(f"panda_link{i}") for i in range(8)):
        X_WB = body.EvalPoseInWorld(context)
        for geometry in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry)
            if not isinstance(shape, Capsule) or "shell" not in inspector.GetName(geometry):
                continue
            X_WG = X_WB @ inspector.GetPoseInFrame(geometry)
            ends = [X_WG.multiply([0.0, 0.0, s * shape.length() / 2]) for s in (-1, 1)]
            assert inspector.GetProperties(geometry, Role.kProximity) is not None
            from_model.append((sorted(map(tuple, np.round(ends, 6))), round(shape.radius(), 6)))
    starts, ends, radii = panda.arm_capsules(q)
    ours = [
        (sorted(map(tuple, np.round([start, end], 6))), round(radius, 6))
        for start, end, radius in zip(starts, ends, radii, strict=True)
    ]
    assert sorted(ours) == sorted(from_model) and len(ours) == 6


def test_dh_home_pose_is_the_familiar_one():
    p_tcp = panda.forward_kinematics_dh(panda.Q_HOME)[-1][:3, 3]
    # Franka's ready pose puts the TCP about 0.31 m in front of and 0.49 m above the base.
    assert p_tcp == pytest.approx([0.307, 0.0, 0.487], abs=2e-3)


def test_tcp_lies_between_the_fingertips(arm_plant):
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, np.concatenate([panda.Q_HOME, [0.03, 0.03]]))
    X_WT = arm_plant.GetFrameByName("panda_tcp").CalcPoseInWorld(context)
    inspector_pads = []
    for finger in ("panda_leftfinger", "panda_rightfinger"):
        body = arm_plant.GetBodyByName(finger)
        X_WF = arm_plant.EvalBodyPoseInWorld(context, body)
        inspector_pads.append(X_WT.inverse() @ X_WF)
    left, right = (X.translation() for X in inspector_pads)
    # Both finger frames sit at the same height along the hand axis, symmetric about the TCP axis.
    assert left[1] == pytest.approx(-right[1], abs=1e-9)
    assert abs(left[1]) == pytest.approx(0.03, abs=1e-9)


def test_limits_equal_the_panda_tables(arm_plant):
    for i, name in enumerate(panda.ARM_JOINT_NAMES):
        joint = arm_plant.GetJointByName(name)
        assert joint.position_lower_limits()[0] == panda.Q_MIN[i]
        assert joint.position_upper_limits()[0] == panda.Q_MAX[i]
        assert joint.velocity_upper_limits()[0] == panda.DQ_MAX[i]
        assert arm_plant.GetJointActuatorByName(name).effort_limit() == panda.TAU_MAX[i]
    for name in panda.FINGER_JOINT_NAMES:
        joint = arm_plant.GetJointByName(name)
        assert joint.position_lower_limits()[0] == 0.0
        assert joint.position_upper_limits()[0] == panda.FINGER_TRAVEL
        assert arm_plant.GetJointActuatorByName(name).effort_limit() == panda.GRASP_FORCE_MAX
    assert arm_plant.num_actuators() == 9


def test_masses_and_inertias_are_the_identified_ones(arm_plant):
    context = arm_plant.CreateDefaultContext()
    for name, link in panda.LINK_INERTIAS.items():
        assert panda.inertia_is_physical(link.inertia), name
        body = arm_plant.GetBodyByName(name)
        assert body.default_mass() == pytest.approx(link.mass)
        M = body.CalcSpatialInertiaInBodyFrame(context)
        assert M.get_com() == pytest.approx(np.array(link.com))
        ixx, iyy, izz, ixy, ixz, iyz = link.inertia
        I_about_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        expected = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        assert np.allclose(I_about_com, expected, atol=1e-9), name


def test_committed_model_files_are_fresh():
    generator = models_dir() / "panda" / "generate_panda.py"
    result = subprocess.run([sys.executable, str(generator), "--check"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
