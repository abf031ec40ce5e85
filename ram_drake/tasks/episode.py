"""One episode of a task: which object instance, where, in what initial state, and how it is judged.

    episode = get_task("close the drawer").make_episode(seed=4, split="evaluation")
    scenario.directives += episode.directives       # the target (+ distractors for Pickup)
    episode.set_initial_state(plant, plant_context) # the drawer 50-90% open
    monitor = episode.make_success_monitor()
    monitor.update(t, plant, plant_context)         # ... every step; monitor.success

Everything is drawn from one random generator seeded by (task name, seed, split), so an episode is
reproducible anywhere. Model instance names: the target is named by its category ("drawer"),
distractors "distractor0_mug", ...
"""

from __future__ import annotations

import dataclasses as dc
import math
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from ram_drake.tasks.objects.library import PICKABLE
from ram_drake.tasks.objects.spec import Alternative, ObjectSpec, PartSpec
from ram_drake.tasks.registry import (
    SHORT_DRAWER_FRACTION,
    SPLITS,
    GeneratedObjects,
    Task,
    TaskError,
    check_split,
)
from ram_drake.tasks.success import SuccessMonitor, SuccessPredicate

DISTRACTOR_REGION = ((0.35, 0.75), (-0.3, 0.3))  # m, x and y ranges of distractor centres in world
CLEARANCE = 0.03  # m between footprints of objects on the table
REST_LIFT = 0.0005  # m: free objects start this far above the table, never inside it
PLACEMENT_TRIES = 200


@dc.dataclass(frozen=True)
class Episode:
    task: Task
    seed: int
    split: str
    instance_seed: int  # the target's instance seed, one of task.instances(split)
    target: ObjectSpec
    distractors: tuple[ObjectSpec, ...]
    initial_dof: float | None  # m or rad: the target joint's initial position (None for Pickup)

    @property
    def objects(self) -> tuple[ObjectSpec, ...]:
        return (self.target, *self.distractors)

    @property
    def directives(self) -> list[ModelDirective]:
        """Model directives adding the episode's objects (append them to a scenario's directives)."""
        directives = []
        for obj in self.objects:
            description = obj.description
            if description.fixed:
                model = AddModel(file=description.file, name=obj.model_instance)
                if obj is self.target and self.initial_dof is not None:
                    model.default_joint_positions = {description.joint.name: [self.initial_dof]}
                directives.append(ModelDirective(add_model=model))
                weld = AddWeld(
                    parent="world",
                    child=f"{obj.model_instance}::{description.base_body}",
                    X_PC=Transform(obj.X_WO),
                )
                directives.append(ModelDirective(add_weld=weld))
            else:
                directives.append(
                    ModelDirective(
                        add_model=AddModel(
                            file=description.file,
                            name=obj.model_instance,
                            default_free_body_pose={description.base_body: Transform(obj.X_WO)},
                        )
                    )
                )
        return directives

    def set_initial_state(self, plant: MultibodyPlant, plant_context: Context) -> None:
        """Put the objects in their initial state: free objects at rest at their poses, the target's
        joint at initial_dof (closed for Open, 50-90% open for Close)."""
        for obj in self.objects:
            instance = plant.GetModelInstanceByName(obj.model_instance)
            if not obj.description.fixed:
                body = plant.GetBodyByName(obj.description.base_body, instance)
                plant.SetFreeBodyPose(plant_context, body, obj.X_WO)
            plant.SetVelocities(plant_context, instance, np.zeros(plant.num_velocities(instance)))
        if self.initial_dof is not None:
            instance = plant.GetModelInstanceByName(self.target.model_instance)
            joint = plant.GetJointByName(self.target.joint.name, instance)
            q = plant.GetPositions(plant_context)
            q[joint.position_start()] = self.initial_dof
            plant.SetPositions(plant_context, q)

    def acceptable_targets(self) -> list[Alternative]:
        """The target's DoFs (with their handles) that do the task, the main one first: for an Open task
        also the object's alternatives (any drawer of a chest of drawers); for Close only the one that
        starts open; for Pickup the object's graspable part (joint None)."""
        main = Alternative(self.target.joint, self.target.handle)
        return [main, *self.target.alternatives] if self.task.kind == "open" else [main]

    def handle_pose(
        self, plant: MultibodyPlant, plant_context: Context, handle: PartSpec | None = None
    ) -> np.ndarray:
        """X_WP (4x4): the target's handle box (or another of its parts, e.g. an acceptable target's
        handle) in world as simulated now (for ram_drake.tasks.part_mask)."""
        handle = handle or self.target.handle
        instance = plant.GetModelInstanceByName(self.target.model_instance)
        body = plant.GetBodyByName(handle.body, instance)
        return (plant.EvalBodyPoseInWorld(plant_context, body) @ handle.X_BP()).GetAsMatrix4()

    def success_predicate(self) -> SuccessPredicate:
        """The task's threshold turned into a limit on the DoF of interest (m or rad)."""
        task, joint = self.task, self.target.joint
        if task.kind == "pickup":
            return SuccessPredicate(limit=task.success_threshold, at_least=True, hold_time=task.hold_time)
        if joint is None:
            raise TaskError(
                f"task {task.name!r} ({task.kind}) needs an object with a joint; "
                f"{self.target.description.file} has none"
            )
        unit, threshold = task.threshold_unit, task.success_threshold
        if unit == "fraction":
            offset = threshold * joint.range
        elif unit == "deg" and joint.type == "revolute":
            offset = math.radians(threshold)
        elif unit == "m" and joint.type == "prismatic":
            offset = min(threshold, SHORT_DRAWER_FRACTION * joint.range) if task.kind == "open" else threshold
        else:
            raise TaskError(
                f"task {task.name!r}: a threshold in {unit!r} does not fit a {joint.type} joint; "
                "use m for prismatic, deg for revolute or fraction for either"
            )
        return SuccessPredicate(
            limit=joint.lower + offset, at_least=task.kind == "open", hold_time=task.hold_time
        )

    def make_success_monitor(self) -> SuccessMonitor:
        joint = self.target.joint
        if self.task.kind == "pickup":
            return SuccessMonitor(self.success_predicate(), self.target.model_instance, None, "m")
        unit = "m" if joint.type == "prismatic" else "rad"
        alternatives = tuple(target.joint.name for target in self.acceptable_targets()[1:])
        return SuccessMonitor(
            self.success_predicate(), self.target.model_instance, joint.name, unit, alternatives
        )

    def joint_frictions(self) -> list[tuple[str, str, float]]:
        """(model instance, joint name, Coulomb friction N or N m) for scenario.joint_frictions
        (ram_drake.station.scenario.JointFriction(*triple))."""
        return [
            (obj.model_instance, joint.name, joint.friction)
            for obj in self.objects
            if obj.joint is not None
            for joint in (obj.joint, *(alternative.joint for alternative in obj.alternatives))
            if joint.friction > 0
        ]

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task.name,
            "seed": self.seed,
            "split": self.split,
            "instance_seed": self.instance_seed,
            "initial_dof": self.initial_dof,
            "success": self.success_predicate().describe("m" if self._dof_is_linear() else "rad"),
            "objects": [_object_dict(obj) for obj in self.objects],
        }

    def _dof_is_linear(self) -> bool:
        return self.task.kind == "pickup" or self.target.joint.type == "prismatic"


def _object_dict(obj: ObjectSpec) -> dict[str, Any]:
    rpy = RollPitchYaw(obj.X_WO.rotation()).vector()
    return {
        "model_instance": obj.model_instance,
        "pose": {"translation": obj.X_WO.translation().tolist(), "rpy_deg": np.degrees(rpy).tolist()},
        **obj.description.to_dict(),
    }


def make_episode(
    task: Task, seed: int, split: str = "evaluation", cache_dir: str | Path | None = None
) -> Episode:
    """Draw an episode of `task` (see Task.make_episode)."""
    check_split(split)
    instances = task.instances(split)
    if not instances:
        raise TaskError(
            f"task {task.name!r} has no {split} instances; use split "
            f"{[s for s in SPLITS if task.instances(s)]}"
        )
    rng = np.random.default_rng([zlib.crc32(task.name.encode()), int(seed), SPLITS.index(split)])
    instance_seed = instances[int(seed) % len(instances)]
    description = task.source.describe(instance_seed, cache_dir)
    pose = task.pose_range
    z = 0.0 if description.fixed else REST_LIFT
    X_WO = _pose(rng, pose.x, pose.y, pose.yaw_deg, z)
    target = ObjectSpec(task.category, description, X_WO)

    initial_dof = None
    if description.joint is not None and task.kind != "pickup":
        joint = description.joint
        initial_dof = float(joint.lower + rng.uniform(*task.initial_open_fraction) * joint.range)

    distractors = []
    low, high = task.num_distractors
    if high > 0:
        others = [c for c in PICKABLE if c != task.category]
        count = int(rng.integers(low, high + 1))
        placed = [(X_WO.translation()[:2], description.footprint_radius)]
        for i, category in enumerate(rng.choice(others, size=min(count, len(others)), replace=False)):
            source = GeneratedObjects(str(category))
            other = source.describe(int(rng.choice(source.instances(split))), cache_dir)
            X_WD = _free_spot(rng, placed, other.footprint_radius)
            distractors.append(ObjectSpec(f"distractor{i}_{category}", other, X_WD))
    return Episode(task, int(seed), split, int(instance_seed), target, tuple(distractors), initial_dof)


def _pose(rng: np.random.Generator, x, y, yaw_deg, z: float) -> RigidTransform:
    yaw = math.radians(rng.uniform(*yaw_deg))
    return RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [rng.uniform(*x), rng.uniform(*y), z])


def _free_spot(rng: np.random.Generator, placed: list, radius: float) -> RigidTransform:
    """A pose in DISTRACTOR_REGION whose footprint keeps CLEARANCE from every placed footprint."""
    (x0, x1), (y0, y1) = DISTRACTOR_REGION
    for _ in range(PLACEMENT_TRIES):
        X = _pose(rng, (x0, x1), (y0, y1), (-180.0, 180.0), REST_LIFT)
        p = X.translation()[:2]
        if all(np.linalg.norm(p - q) >= radius + r + CLEARANCE for q, r in placed):
            placed.append((p, radius))
            return X
    raise TaskError(
        f"no free spot for a distractor in x {DISTRACTOR_REGION[0]}, y {DISTRACTOR_REGION[1]} m "
        f"after {PLACEMENT_TRIES} tries; use fewer distractors"
    )
