"""User-supplied tasks: an SDF/URDF model plus a YAML spec, so RAM can be tested on one's own assets.

A spec (the built-in objects are described by the same `object:` section, written beside each
generated model as <model>.yaml):

    name: open the toolbox                 # the task name an instruction resolves to
    paraphrases: [lift the toolbox lid]
    kind: open                             # open | close | pickup
    success_threshold: 30                  # in threshold_unit
    threshold_unit: deg                    # m (prismatic; pickup) | deg (revolute) | fraction (of the range)
    time_limit: 20                         # s
    hold_time: 0                           # s the predicate must hold (pickup: 1)
    initial_open_fraction: [0.0, 0.0]      # of the range, within [0, 1] (close: e.g. [0.5, 0.9])
    num_distractors: [0, 0]                # built-in pickable objects placed around it (>= 0)
    pose_range: {x: [0.55, 0.62], y: [-0.1, 0.1], yaw_deg: [-20, 20]}   # m, m, deg: frame O in world
    object:
      category: toolbox
      file: toolbox.sdf                    # relative to the spec, or a package:// or file:// URL
      base_body: base                      # welded at the pose if fixed, else a free body
      fixed: true                          # false for a pickup object
      joint: {name: lid_hinge, type: revolute, axis_O: [0, 1, 0], origin_O: [0.3, 0, 0.2],  # unit axis
              lower: 0.0, upper: 1.6, damping: 0.1, friction: 0.05}   # m or rad; omit for pickup
      handle: {body: lid, size: [0.02, 0.1, 0.014], translation: [-0.3, 0, 0.03], rpy: [0, 0, 0],
               p_OB: [0.3, 0, 0.2], closing_axis: [0, 0, 1]}
               # m, rad: the grip box in the body; the body in O when closed; fingers close along
      footprint_radius: 0.3                # m

Frames and units: O is the base body's frame (its origin on the table top, x_O pointing from the
object's front into it, z_O up; ram_drake.tasks.objects.spec); lengths in m, angles in rad except
pose_range.yaw_deg. axis_O and origin_O give the true motion RAM's transferred direction is judged
against (`ram-drake diagnose`), p_OB places the handle without a simulator (the camera0 check
below); all three must agree with the model. joint.damping is not used for a user model (its own
<damping> applies); joint.friction is applied by the station.

`ram-drake tasks add SPEC.yaml` checks the spec against the model and says what disagrees: the
bodies and the joint exist, the joint's type, limits, axis (its sign included) and origin match,
the handle is on a body the joint moves, sits where p_OB says and within the footprint, the moving
bodies have mass, and every pose in pose_range stands the object on the table (a handle outside
camera0's view is a warning). It stores the spec in the user task directory ($RAM_DRAKE_TASKS, else
~/.config/ram_drake/tasks; `--task-dir DIR` for one command). The model file stays where it is; the
stored spec points at it.
"""

from __future__ import annotations

import dataclasses as dc
import logging
import math
import os
import re
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydrake.math import RigidTransform, RotationMatrix

from ram_drake.fields import check_fields
from ram_drake.tasks.objects.spec import ObjectDescription, ObjectSpec, ObjectSpecError, as_number
from ram_drake.tasks.registry import (
    KINDS,
    TASKS,
    THRESHOLD_UNITS,
    PoseRange,
    Task,
    TaskError,
    check_split,
    get_task,
    resolve_task,
)

TASKS_ENV = "RAM_DRAKE_TASKS"
TASK_FIELDS = {
    "name",
    "paraphrases",
    "kind",
    "success_threshold",
    "threshold_unit",
    "time_limit",
    "hold_time",
    "initial_open_fraction",
    "num_distractors",
    "pose_range",
    "object",
}
RESERVED_INSTANCES = {"panda", "hand", "table"}  # model instance names the station already uses
REQUIRED_FIELDS = ("name", "kind", "success_threshold", "threshold_unit", "pose_range", "object")
TABLE_TOP_X = (-0.25, 1.35)  # m, the work table's top in world (models/table/table.sdf)
TABLE_TOP_Y = (-0.5, 0.5)  # m
HANDLE_OUTSIDE_FOOTPRINT = 0.05  # m a handle may stand out of the footprint circle about O
HANDLE_OFF_GEOMETRY = 0.03  # m the handle point may lie from its body's collision geometry
SAME_AXIS_COSINE = 0.999  # spec and model axes within 2.6 degrees
SAME_POINT_DISTANCE = 0.01  # m between the spec's and the model's joint origin or body position

log = logging.getLogger(__name__)


class TaskSpecError(TaskError):
    """A user task spec is malformed or disagrees with its model; the message names the field."""


def task_directory(task_dir: str | Path | None = None) -> Path:
    """task_dir, or by default the user task directory: $RAM_DRAKE_TASKS or ~/.config/ram_drake/tasks."""
    if task_dir is not None:
        return Path(task_dir)
    return Path(os.environ.get(TASKS_ENV, Path.home() / ".config" / "ram_drake" / "tasks"))


@dc.dataclass(frozen=True)
class UserObject:
    """A task's one user-supplied object: evaluation only (it is never in the memory)."""

    description: ObjectDescription

    def instances(self, split: str) -> list[int]:
        check_split(split)
        return [0] if split == "evaluation" else []

    def describe(self, instance_seed: int, cache_dir: str | Path | None) -> ObjectDescription:
        return self.description


def load_task_spec(path: str | Path) -> Task:
    """Read a task spec YAML (format in the module docstring) into a Task; TaskSpecError if invalid."""
    path = Path(path)
    if not path.is_file():
        raise TaskSpecError(f"task spec {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise TaskSpecError(f"{path}: not valid YAML ({error})") from None
    return task_from_dict(data, path.parent, str(path))


def task_from_dict(data: Any, base_dir: Path, where: str) -> Task:
    check_fields(data, REQUIRED_FIELDS, TASK_FIELDS, where, TaskSpecError)
    kind, unit = data["kind"], data["threshold_unit"]
    if kind not in KINDS:
        raise TaskSpecError(f"{where}: kind {kind!r} is not one of {list(KINDS)}")
    if unit not in THRESHOLD_UNITS:
        raise TaskSpecError(f"{where}: threshold_unit {unit!r} is not one of {list(THRESHOLD_UNITS)}")
    object_data = dict(data["object"]) if isinstance(data["object"], dict) else data["object"]
    try:
        if isinstance(object_data, dict) and "file" in object_data:
            object_data["file"] = _resolve_file(str(object_data["file"]), base_dir)
        description = ObjectDescription.from_dict(object_data, f"{where}: object")
    except ObjectSpecError as error:
        raise TaskSpecError(str(error)) from None
    if description.category in RESERVED_INSTANCES:
        raise TaskSpecError(
            f"{where}: object.category {description.category!r} is taken by the station's "
            f"{sorted(RESERVED_INSTANCES)} models; name the object otherwise"
        )
    if (description.joint is None) != (kind == "pickup"):
        raise TaskSpecError(
            f"{where}: a {kind} task needs an object {'without' if kind == 'pickup' else 'with'} a joint"
        )
    if kind == "pickup":
        units, dof = ("m",), "a lift height"
    else:
        units = ("fraction", "m" if description.joint.type == "prismatic" else "deg")
        dof = f"a {description.joint.type} joint"
    if unit not in units:
        raise TaskSpecError(f"{where}: threshold_unit {unit!r} does not fit {dof}; use one of {list(units)}")
    if kind == "pickup" and description.fixed:
        raise TaskSpecError(f"{where}: object.fixed: a pickup object must be free (fixed: false)")
    paraphrases = data.get("paraphrases", [])
    if not isinstance(paraphrases, list):
        raise TaskSpecError(f"{where}: paraphrases must be a list of instructions, got {paraphrases!r}")
    pose = data["pose_range"]
    check_fields(pose, ("x", "y", "yaw_deg"), (), f"{where}: pose_range", TaskSpecError)
    pose_range = PoseRange(**{k: _pair(pose[k], f"{where}: pose_range.{k}") for k in ("x", "y", "yaw_deg")})
    _check_on_table(pose_range, description.footprint_radius, where)
    opened = _pair(data.get("initial_open_fraction", [0.0, 0.0]), f"{where}: initial_open_fraction")
    if opened[0] < 0.0 or opened[1] > 1.0:
        raise TaskSpecError(f"{where}: initial_open_fraction {list(opened)} must lie within [0, 1]")
    distractors = _pair(data.get("num_distractors", [0, 0]), f"{where}: num_distractors")
    if distractors[0] < 0 or any(n != int(n) for n in distractors):
        raise TaskSpecError(f"{where}: num_distractors {list(distractors)} must be whole numbers >= 0")
    threshold = _number(data["success_threshold"], f"{where}: success_threshold")
    time_limit = _number(data.get("time_limit", 30.0), f"{where}: time_limit")
    hold_time = _number(data.get("hold_time", 0.0), f"{where}: hold_time")
    if threshold <= 0 or time_limit <= 0 or hold_time < 0:
        raise TaskSpecError(
            f"{where}: success_threshold ({threshold}) and time_limit ({time_limit}) must be positive, "
            f"hold_time ({hold_time}) not negative"
        )
    return Task(
        name=str(data["name"]).strip().lower(),
        paraphrases=tuple(str(p) for p in paraphrases),
        category=description.category,
        kind=kind,
        success_threshold=threshold,
        threshold_unit=unit,
        time_limit=time_limit,
        pose_range=pose_range,
        source=UserObject(description),
        initial_open_fraction=opened,
        num_distractors=(int(distractors[0]), int(distractors[1])),
        hold_time=hold_time,
    )


def _number(value: Any, where: str) -> float:
    try:
        return as_number(value, where)
    except ObjectSpecError as error:
        raise TaskSpecError(str(error)) from None


def _pair(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise TaskSpecError(f"{where} must be a [low, high] pair, got {value!r}")
    low, high = _number(value[0], where), _number(value[1], where)
    if low > high:
        raise TaskSpecError(f"{where}: low {low} exceeds high {high}")
    return low, high


def _resolve_file(file: str, base_dir: Path) -> str:
    if file.startswith("file://"):  # as `tasks add` stores it: the model may have moved since
        path = Path(urllib.parse.unquote(urllib.parse.urlparse(file).path))
        if not path.is_file():
            raise ObjectSpecError(
                f"object.file {file!r}: {path} does not exist (moved or deleted since the task was added? "
                "`ram-drake tasks add` the spec again)"
            )
        return file
    if re.match(r"^[a-z]+://", file):
        return file
    path = (base_dir / file).resolve()
    if not path.is_file():
        raise ObjectSpecError(f"object.file {file!r}: {path} does not exist")
    return path.as_uri()


def _check_on_table(pose: PoseRange, radius: float, where: str) -> None:
    """Every pose in the range stands the object on the table top: its frame O at least half its
    footprint_radius in from the edges (the footprint circle bounds the object about O, so a real
    object fills only part of it; the built-in furniture overhangs the full circle by up to 6 cm)."""
    inset = radius / 2
    for axis, (table_low, table_high) in (("x", TABLE_TOP_X), ("y", TABLE_TOP_Y)):
        low, high = getattr(pose, axis)
        if low < table_low + inset - 1e-9 or high > table_high - inset + 1e-9:
            raise TaskSpecError(
                f"{where}: pose_range.{axis} {[low, high]} puts the object off the table top: with "
                f"footprint_radius {radius:g} m its frame O must stay within {axis} = "
                f"{table_low + inset:.3g}..{table_high - inset:.3g} m (the table top spans {axis} = "
                f"{table_low:g}..{table_high:g} m in world)"
            )


def check_against_model(task: Task) -> None:
    """Parse the task's model and check the spec against it (the module docstring lists what);
    TaskSpecError says what disagrees."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from ram_drake.station.models import make_parser

    description = task.source.describe(0, None)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    try:
        instances = make_parser(plant).AddModels(url=description.file)
    except RuntimeError as error:
        raise TaskSpecError(f"task {task.name!r}: cannot parse {description.file}: {error}") from None
    instance = instances[0]
    for role, body in (("base_body", description.base_body), ("handle.body", description.handle.body)):
        if not plant.HasBodyNamed(body, instance):
            names = [plant.get_body(b).name() for b in plant.GetBodyIndices(instance)]
            raise TaskSpecError(
                f"task {task.name!r}: object.{role} {body!r} is not a body of the model; "
                f"its bodies are {names}"
            )
    spec = description.joint
    if spec is None:
        plant.Finalize()
        _check_masses(task, plant, plant.GetBodyIndices(instance), "the object")
        return
    if not plant.HasJointNamed(spec.name, instance):
        names = [plant.get_joint(j).name() for j in plant.GetJointIndices(instance)]
        raise TaskSpecError(
            f"task {task.name!r}: object.joint.name {spec.name!r} is not a joint of the "
            f"model; its joints are {names}"
        )
    joint = plant.GetJointByName(spec.name, instance)
    if joint.type_name() != spec.type:
        raise TaskSpecError(
            f"task {task.name!r}: joint {spec.name!r} is {joint.type_name()} in the model, "
            f"{spec.type} in the spec"
        )
    lower, upper = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
    if spec.lower < lower - 1e-6 or spec.upper > upper + 1e-6:  # model files round to 6 digits
        raise TaskSpecError(
            f"task {task.name!r}: spec range [{spec.lower}, {spec.upper}] exceeds the "
            f"model's joint limits [{lower}, {upper}]"
        )
    plant.Finalize()
    _check_joint_and_handle(task, description, plant, instance)
    _check_handle_on_its_body(task, description, builder.Build(), plant, scene_graph, instance)


def _check_joint_and_handle(task: Task, description: ObjectDescription, plant, instance) -> None:
    """The spec's axis_O, origin_O and handle (body, p_OB, place) against the model, at q = 0."""
    spec, name = description.joint, task.name
    joint = plant.GetJointByName(spec.name, instance)
    context = plant.CreateDefaultContext()
    if spec.type == "revolute":
        joint.set_angle(context, 0.0)
        axis_F = joint.revolute_axis()
    else:
        joint.set_translation(context, 0.0)
        axis_F = joint.translation_axis()
    frame_O = plant.GetBodyByName(description.base_body, instance).body_frame()
    X_OF = joint.frame_on_parent().CalcPose(context, frame_O)
    axis_O = X_OF.rotation().multiply(np.asarray(axis_F))
    cosine = float(np.dot(axis_O, spec.axis_O))
    model_axis = _rounded(axis_O)
    if cosine < -SAME_AXIS_COSINE:
        raise TaskSpecError(
            f"task {name!r}: object.joint.axis_O {list(spec.axis_O)} is the model's joint axis reversed "
            f"({model_axis} in O): the spec's sign decides which way is open; use {model_axis}"
        )
    if cosine < SAME_AXIS_COSINE:
        raise TaskSpecError(
            f"task {name!r}: object.joint.axis_O {list(spec.axis_O)} is not the model's joint axis, "
            f"{model_axis} in O (the base body's frame)"
        )
    p_OF = X_OF.translation()
    if spec.type == "revolute":
        offset = np.asarray(spec.origin_O) - p_OF
        off_axis = float(np.linalg.norm(offset - np.dot(offset, axis_O) * axis_O))
        if off_axis > SAME_POINT_DISTANCE:
            raise TaskSpecError(
                f"task {name!r}: object.joint.origin_O {list(spec.origin_O)} is {off_axis:.3f} m off the "
                f"model's hinge line (through {_rounded(p_OF)} in O along {model_axis})"
            )
    handle = description.handle
    body = plant.GetBodyByName(handle.body, instance)
    moved = plant.GetBodiesKinematicallyAffectedBy([joint.index()])
    if body.index() not in moved:
        names = [plant.get_body(index).name() for index in moved]
        raise TaskSpecError(
            f"task {name!r}: object.handle.body {handle.body!r} does not move with joint {spec.name!r}, "
            f"which moves {names}: put the handle on one of those"
        )
    _check_masses(task, plant, moved, f"joint {spec.name!r}")
    X_OB = body.body_frame().CalcPose(context, frame_O)
    p_OB = X_OB.translation()
    if np.linalg.norm(p_OB - np.asarray(handle.p_OB)) > SAME_POINT_DISTANCE:
        raise TaskSpecError(
            f"task {name!r}: object.handle.p_OB {list(handle.p_OB)} but the model puts body {handle.body!r} "
            f"at {_rounded(p_OB)} in O with the joint at 0: set p_OB to that (it is [0, 0, 0] when omitted)"
        )
    p_OP = (X_OB @ handle.X_BP()).translation()
    distance, radius = float(np.hypot(p_OP[0], p_OP[1])), description.footprint_radius
    if distance > radius + HANDLE_OUTSIDE_FOOTPRINT:
        raise TaskSpecError(
            f"task {name!r}: the handle sits {distance:.2f} m from O (at {_rounded(p_OP)}), "
            f"outside the object's footprint_radius {radius:g} m: check handle.translation (in body "
            f"{handle.body!r}'s frame) and footprint_radius"
        )


def _check_handle_on_its_body(
    task: Task, description: ObjectDescription, diagram, plant, scene_graph, instance
) -> None:
    """The handle point on (or within HANDLE_OFF_GEOMETRY of) its body's collision geometry, with
    the joint at 0: the hand closes there. A body whose shapes SceneGraph cannot measure a point's
    distance to (meshes) is not checked."""
    handle = description.handle
    body = plant.GetBodyByName(handle.body, instance)
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    frame_O = plant.GetBodyByName(description.base_body, instance).body_frame()
    X_WO = frame_O.CalcPoseInWorld(plant_context)
    p_OP = (body.body_frame().CalcPose(plant_context, frame_O) @ handle.X_BP()).translation()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    distances = [
        result.distance
        for result in query.ComputeSignedDistanceToPoint(X_WO @ p_OP)
        if plant.GetBodyFromFrameId(inspector.GetFrameId(result.id_G)) == body
    ]
    if distances and min(distances) > HANDLE_OFF_GEOMETRY:
        raise TaskSpecError(
            f"task {task.name!r}: the handle point (at {_rounded(p_OP)} in O) is {min(distances):.2f} m "
            f"from body {handle.body!r}'s geometry, where the hand closes on it: check "
            f"handle.translation (in body {handle.body!r}'s frame)"
        )


def _rounded(vector) -> list[float]:
    return [round(float(value), 4) for value in vector]


def _check_masses(task: Task, plant, bodies, what: str) -> None:
    """The bodies that move (with the joint, or the whole free object) need mass to be simulated."""
    massless = [
        plant.get_body(index).name() for index in bodies if not plant.get_body(index).default_mass() > 0
    ]
    if massless:
        raise TaskSpecError(
            f"task {task.name!r}: bodies {massless} moved by {what} have zero mass: give each an "
            "<inertial> with a positive <mass> and its inertia"
        )


def visibility_warnings(task: Task) -> list[str]:
    """A warning for each corner of pose_range at which the handle centre falls outside camera0's
    image in the default scenario (RAM perceives the object through camera0): what the spec allows
    but may not work."""
    from ram_drake.geometry import project_points
    from ram_drake.station.commands import DEFAULT_SCENARIO_FILE
    from ram_drake.station.scenario import camera_intrinsics, camera_pose_in_world, load_scenario

    description = task.source.describe(0, None)
    config = load_scenario(DEFAULT_SCENARIO_FILE).cameras["camera0"]
    intrinsics, X_WC = camera_intrinsics(config), camera_pose_in_world(config)
    pose = task.pose_range
    warnings = []
    for x in dict.fromkeys(pose.x):  # each distinct corner once
        for y in dict.fromkeys(pose.y):
            for yaw_deg in dict.fromkeys(pose.yaw_deg):
                X_WO = RigidTransform(RotationMatrix.MakeZRotation(math.radians(yaw_deg)), [x, y, 0.0])
                p_WP = ObjectSpec(task.category, description, X_WO).handle_pose_in_world().translation()
                p_CP = np.linalg.solve(X_WC, np.append(p_WP, 1.0))[:3]
                u, v = project_points(intrinsics, p_CP)[0] if p_CP[2] > 0 else (math.inf, math.inf)
                if not (0 <= u < intrinsics.width and 0 <= v < intrinsics.height):
                    warnings.append(
                        f"task {task.name!r}: at x = {x:g} m, y = {y:g} m, yaw {yaw_deg:g} deg the handle is "
                        "outside camera0's image: RAM will not see it there (narrow pose_range)"
                    )
    return warnings


def add_user_task(spec_path: str | Path, task_dir: str | Path | None = None) -> Path:
    """Validate a spec against its model and store it (with an absolute model URL) in task_dir."""
    spec_path = Path(spec_path)
    task = load_task_spec(spec_path)
    if task.name in TASKS:
        raise TaskSpecError(f"{spec_path}: {task.name!r} is a built-in task; give the user task another name")
    check_against_model(task)
    for warning in visibility_warnings(task):
        log.warning(warning)
    data = yaml.safe_load(spec_path.read_text())
    data["name"] = task.name
    data["object"]["file"] = task.source.description.file
    directory = task_directory(task_dir)
    directory.mkdir(parents=True, exist_ok=True)
    out = directory / spec_file_name(task.name)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def spec_file_name(name: str) -> str:
    """The file `tasks add` stores a task named `name` in: "open the toolbox" -> open_the_toolbox.yaml."""
    return re.sub(r"[^a-z0-9]+", "_", name).strip("_") + ".yaml"


def load_checked_spec(path: Path) -> Task:
    """The task of a stored spec file, checked against its model (TaskSpecError says what is wrong)."""
    task = load_task_spec(path)
    check_against_model(task)
    return task


def load_user_tasks(task_dir: str | Path | None = None) -> dict[str, Task]:
    """Every valid task spec (*.yaml) in task_dir (default: the user task directory, if it exists).

    An invalid spec, or one that disagrees with its model (check_against_model: a spec written into
    the directory by hand, or a model edited since `tasks add`), is skipped with a warning on stderr
    naming the file and what is wrong, so one stale file does not hide the other tasks (the built-in
    ones included).
    """
    directory = task_directory(task_dir)
    if not directory.is_dir():
        if task_dir is not None:
            raise TaskSpecError(f"task directory {directory} does not exist")
        return {}
    tasks = {}
    for path in sorted(directory.glob("*.yaml")):
        try:
            task = load_checked_spec(path)
        except TaskSpecError as error:
            log.warning("skipping the user task spec %s: %s", path, error)
            continue
        tasks[task.name] = task
    return tasks


def _stored_task(name: str, directory: Path) -> Task | None:
    """The task named `name` from the file `tasks add` stored it in, if that file holds a valid spec
    of that name that agrees with its model; None otherwise (the caller then reads every spec, and
    says what is wrong with this one)."""
    path = directory / spec_file_name(name)
    if not path.is_file():
        return None
    try:
        task = load_checked_spec(path)
    except TaskSpecError:
        return None
    return task if task.name == name else None


def available_tasks(task_dir: str | Path | None = None) -> dict[str, Task]:
    """The 13 built-in tasks and the user's tasks; built-in names win."""
    return {**load_user_tasks(task_dir), **TASKS}


def find_task(name_or_instruction: str, task_dir: str | Path | None = None) -> Task:
    """A task (built-in, or the user's own in task_dir, default $RAM_DRAKE_TASKS) by its name, or the
    task a free instruction asks for; TaskError says why none matched and where user tasks come from.
    A built-in task's name is answered without reading the user's task directory (built-in names win)."""
    if name_or_instruction in TASKS and (task_dir is None or Path(task_dir).is_dir()):
        return TASKS[name_or_instruction]
    directory = task_directory(task_dir)
    if name_or_instruction not in TASKS:  # a user task's name: its own file first, not every spec's model
        task = _stored_task(name_or_instruction, directory)
        if task is not None:
            return task
    tasks = available_tasks(task_dir)
    if name_or_instruction in tasks:
        return get_task(name_or_instruction, tasks)
    try:
        return resolve_task(name_or_instruction, tasks)
    except TaskError as error:
        raise TaskError(
            f"{error}. `ram-drake tasks list` shows every task; user tasks are read from {directory} "
            f"(--task-dir DIR or ${TASKS_ENV} to read another directory) and `ram-drake tasks add "
            "SPEC.yaml` adds one"
        ) from None
