"""The 13 tasks of the paper's simulation table, and how an instruction picks one.

    from ram_drake.tasks.registry import TASKS, get_task, resolve_task
    task = get_task("open the drawer")
    task = resolve_task("please open the drawer to find utensils")   # word overlap, synonyms
    episode = task.make_episode(seed=3, split="evaluation")

Thresholds (REFERENCE.md section 2; at least as strict as public benchmarks):
- open, prismatic: the drawer is out by >= 0.15 m, or by >= 75% of its travel if that is shorter;
  in a chest of several drawers any drawer counts (the instruction names none: "open the drawer");
- open, revolute: >= 45 deg (a trashcan lid >= 30 deg);
- close: within 5% of the joint's range of closed (threshold unit "fraction" of the range);
- pickup: the object's centre of mass >= 0.10 m above its rest height, held for 1 s.
Memory instances (seeds 0..9) build the affordance memory; evaluation instances (seeds 1000..1009)
never appear in it.
"""

from __future__ import annotations

import dataclasses as dc
import re
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from ram_drake.instructions import instruction_words

if TYPE_CHECKING:  # the object library imports pydrake: keep the registry light
    from ram_drake.tasks.episode import Episode
    from ram_drake.tasks.objects.spec import ObjectDescription

KINDS = ("open", "close", "pickup")
SPLITS = ("memory", "evaluation")
THRESHOLD_UNITS = ("m", "deg", "fraction")
MEMORY_INSTANCES = tuple(range(10))
EVALUATION_INSTANCES = tuple(range(1000, 1010))
SHORT_DRAWER_FRACTION = 0.75  # an open drawer may instead be out by this fraction of its travel


class TaskError(ValueError):
    """An unknown task, split or instruction; the message lists what is valid."""


@dc.dataclass(frozen=True)
class PoseRange:
    """Where an episode places the object frame O in world: uniform x, y (m) and yaw (deg)."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw_deg: tuple[float, float]


class ObjectSource(Protocol):
    """Where a task's objects come from: the generated library or a user's model file."""

    def instances(self, split: str) -> list[int]: ...

    def describe(self, instance_seed: int, cache_dir: str | Path | None) -> ObjectDescription: ...


@dc.dataclass(frozen=True)
class GeneratedObjects:
    """Instances of a built-in category, generated from their seeds (ram_drake.tasks.objects.library)."""

    category: str

    def instances(self, split: str) -> list[int]:
        check_split(split)
        return list(MEMORY_INSTANCES if split == "memory" else EVALUATION_INSTANCES)

    def describe(self, instance_seed: int, cache_dir: str | Path | None) -> ObjectDescription:
        from ram_drake.tasks.objects.library import generate_object, sample_parameters

        return generate_object(self.category, sample_parameters(self.category, instance_seed), cache_dir)


@dc.dataclass(frozen=True)
class Task:
    name: str  # the paper's task name, lower case: "open the drawer"
    paraphrases: tuple[str, ...]  # other instructions meaning the same
    category: str  # object category; also the object name in the instruction
    kind: str  # "open" | "close" | "pickup"
    success_threshold: float  # in threshold_unit; see the module docstring
    threshold_unit: str  # "m", "deg" or "fraction" (of the joint's range, for close)
    time_limit: float  # s of simulated time an episode may take
    pose_range: PoseRange
    source: ObjectSource
    initial_open_fraction: tuple[float, float] = (0.0, 0.0)  # of the range, uniform; Close: 0.5..0.9
    num_distractors: tuple[int, int] = (0, 0)  # inclusive range; Pickup: 2..3 from other categories
    hold_time: float = 0.0  # s the success predicate must hold (Pickup: 1 s)

    def instances(self, split: str) -> list[int]:
        """The object-instance seeds of a split ("memory" or "evaluation")."""
        return self.source.instances(split)

    def make_episode(
        self, seed: int, split: str = "evaluation", cache_dir: str | Path | None = None
    ) -> Episode:
        """A deterministic episode per (task, seed, split); models are written to cache_dir
        (default ~/.cache/ram_drake/objects or $RAM_DRAKE_CACHE/objects)."""
        from ram_drake.tasks.episode import make_episode

        return make_episode(self, seed, split, cache_dir)

    def to_dict(self) -> dict[str, Any]:
        """The task as listed by `ram-drake tasks list --json`."""
        return {
            "name": self.name,
            "paraphrases": list(self.paraphrases),
            "category": self.category,
            "kind": self.kind,
            "success_threshold": self.success_threshold,
            "threshold_unit": self.threshold_unit,
            "hold_time_s": self.hold_time,
            "time_limit_s": self.time_limit,
            "memory_instances": len(self.instances("memory")),
            "evaluation_instances": len(self.instances("evaluation")),
            "pose_range": dc.asdict(self.pose_range),
            "distractors": list(self.num_distractors),
        }


def check_split(split: str) -> None:
    if split not in SPLITS:
        raise TaskError(f"unknown split {split!r}; use one of {list(SPLITS)}")


# Object frames O at the object's front (articulated) or centre (pickable): see objects/spec.py.
# Fronts stand 0.62-0.7 m out: the Panda pulls a handle towards itself with its hand pointing
# forward, which it cannot do much closer than ~0.4 m; backs stay on the table (x <= 1.15 m).
FURNITURE_POSES = PoseRange(x=(0.62, 0.7), y=(-0.1, 0.1), yaw_deg=(-15.0, 15.0))
# A drawer to close stands 50-90% open, its front up to 0.2 m nearer: the hand pushes it level only
# from further out (closer, the Panda reaches a low front with a level hand only folded over itself).
DRAWER_CLOSE_POSES = PoseRange(x=(0.74, 0.8), y=(-0.1, 0.1), yaw_deg=(-15.0, 15.0))
# A dishwasher door folds down towards the robot, bringing its handle ~0.25 m nearer and lower: stand
# it back. At 0.68-0.74 m the arm folded onto itself (joints 4 and 5 at their limits) and pulls stalled
# at 43-44 deg (the oracle opened 8 of 10 of the memory split; here 10, the doors 50-75 deg open).
DISHWASHER_POSES = PoseRange(x=(0.74, 0.80), y=(-0.08, 0.08), yaw_deg=(-10.0, 10.0))
# A trashcan lid's handle is grasped from above and rises away as it opens: bring the can closer.
# A refrigerator door's handle swings ~0.3 m towards the robot by 45 deg: nearer, the arm folded onto
# its own base and the pull stalled after 0.21-0.23 m (0/3 at x 0.62-0.7).
FRIDGE_POSES = PoseRange(x=(0.76, 0.82), y=(-0.1, 0.1), yaw_deg=(-15.0, 15.0))
# Side-hinged doors opened by 45 deg swing their handle 0.25-0.3 m towards the robot, as the fridge's
# does: at 0.62-0.7 m the arm folded in and the pull stalled (the oracle opened 5 of 10 cabinets and
# 8-9 of 10 microwaves of the memory split; stood back as here, 9 and 10). The backs stay on the table.
OPEN_CABINET_POSES = PoseRange(x=(0.70, 0.78), y=(-0.1, 0.1), yaw_deg=(-15.0, 15.0))
OPEN_MICROWAVE_POSES = PoseRange(x=(0.70, 0.76), y=(-0.1, 0.1), yaw_deg=(-15.0, 15.0))
TRASHCAN_POSES = PoseRange(x=(0.45, 0.55), y=(-0.1, 0.1), yaw_deg=(-20.0, 20.0))
TABLETOP_POSES = PoseRange(x=(0.45, 0.62), y=(-0.15, 0.15), yaw_deg=(-45.0, 45.0))
CLOSE_FROM = (0.5, 0.9)
PICKUP_DISTRACTORS = (2, 3)


def _articulated(
    kind: str,
    category: str,
    paraphrases: tuple[str, ...],
    threshold: float,
    unit: str,
    poses: PoseRange = FURNITURE_POSES,
    time_limit: float = 30.0,
) -> Task:
    return Task(
        name=f"{kind} the {category}",
        paraphrases=paraphrases,
        category=category,
        kind=kind,
        success_threshold=threshold,
        threshold_unit=unit,
        time_limit=time_limit,
        pose_range=poses,
        source=GeneratedObjects(category),
        initial_open_fraction=CLOSE_FROM if kind == "close" else (0.0, 0.0),
    )


def _pickup(category: str, paraphrases: tuple[str, ...]) -> Task:
    return Task(
        name=f"pickup the {category}",
        paraphrases=paraphrases,
        category=category,
        kind="pickup",
        success_threshold=0.10,
        threshold_unit="m",
        time_limit=20.0,
        pose_range=TABLETOP_POSES,
        source=GeneratedObjects(category),
        num_distractors=PICKUP_DISTRACTORS,
        hold_time=1.0,
    )


_TASK_LIST = [
    _articulated(
        "open",
        "drawer",
        ("pull the drawer open", "open the drawer to find utensils"),
        0.15,
        "m",
        time_limit=20.0,
    ),
    _articulated(
        "close",
        "drawer",
        ("push the drawer shut", "shut the open drawer"),
        0.05,
        "fraction",
        poses=DRAWER_CLOSE_POSES,
        time_limit=20.0,
    ),
    _articulated(
        "open",
        "cabinet",
        ("open the cabinet door", "swing the cupboard door open"),
        45.0,
        "deg",
        poses=OPEN_CABINET_POSES,
    ),
    _articulated("close", "cabinet", ("close the cabinet door", "shut the cupboard"), 0.05, "fraction"),
    _articulated(
        "open",
        "microwave",
        ("open the microwave door", "pull the microwave open"),
        45.0,
        "deg",
        poses=OPEN_MICROWAVE_POSES,
    ),
    _articulated("close", "microwave", ("close the microwave door", "shut the microwave"), 0.05, "fraction"),
    _articulated(
        "open",
        "dishwasher",
        ("pull down the dishwasher door", "open the dishwasher door"),
        45.0,
        "deg",
        poses=DISHWASHER_POSES,
    ),
    _articulated(
        "open",
        "refrigerator",
        ("open the fridge", "open the refrigerator door"),
        45.0,
        "deg",
        poses=FRIDGE_POSES,
    ),
    _articulated(
        "open", "trashcan", ("lift the trash can lid", "open the bin"), 30.0, "deg", poses=TRASHCAN_POSES
    ),
    _pickup("pot", ("pick up the pot", "lift the cooking pot")),
    _pickup("mug", ("pick up the mug", "grab the cup by its handle")),
    _pickup("bowl", ("pick up the bowl", "lift the bowl from the table")),
    _pickup("bottle", ("pick up the bottle", "grab the water bottle")),
]
TASKS: dict[str, Task] = {task.name: task for task in _TASK_LIST}


def get_task(name: str, tasks: Mapping[str, Task] | None = None) -> Task:
    """The task named exactly `name` (lower case, as in TASKS); TaskError lists the valid names."""
    tasks = TASKS if tasks is None else tasks
    if name not in tasks:
        raise TaskError(
            f"unknown task {name!r}; valid tasks are {sorted(tasks)} (or give a free instruction "
            "to resolve_task)"
        )
    return tasks[name]


# Words an instruction may use for a task's verb or object, mapped to the registry's words.
VERB_WORDS = {
    "open": "open",
    "pull": "open",
    "close": "close",
    "shut": "close",
    "push": "close",
    "pickup": "pickup",
    "pick": "pickup",
    "grab": "pickup",
    "grasp": "pickup",
    "take": "pickup",
}
OBJECT_WORDS = {
    "fridge": "refrigerator",
    "cupboard": "cabinet",
    "bin": "trashcan",
    "garbage": "trashcan",
    "dustbin": "trashcan",
    "cup": "mug",
    "saucepan": "pot",
}
PHRASES = {"pick up": "pickup", "trash can": "trashcan", "garbage can": "trashcan", "trash bin": "trashcan"}


def _words(text: str) -> list[str]:
    text = text.lower()
    for phrase, word in PHRASES.items():
        text = text.replace(phrase, word)
    # Possessives and compounds count as their parts here: "the fridge's door", "pick-up".
    words = [part for word in instruction_words(text) for part in re.split(r"'s\b|['-]", word) if part]
    return [w[:-1] if w.endswith("s") and len(w) > 3 and w[:-1] in _VOCABULARY else w for w in words]


_VOCABULARY = {task.category for task in _TASK_LIST} | set(OBJECT_WORDS)


def resolve_task(instruction: str, tasks: Mapping[str, Task] | None = None) -> Task:
    """The task an instruction asks for: an exact name, else a task whose object the instruction
    names (synonyms such as "fridge" count) and, if it has a verb word ("open", "shut", "grab", ...),
    whose kind that verb is; ties go to word overlap with the task's name and paraphrases (so "lift
    the bin lid", with no verb word, opens the trashcan and "lift the bowl" picks it up).

    A light fallback for the perception side's neural task retrieval; TaskError if no task's
    object is named, or if none of the named object's tasks does what the verb asks ("close the
    fridge", "open the mug").
    """
    tasks = TASKS if tasks is None else tasks
    if instruction in tasks:
        return tasks[instruction]
    words = _words(instruction)
    objects = {OBJECT_WORDS.get(w, w) for w in words}
    verbs = {VERB_WORDS[w] for w in words if w in VERB_WORDS}
    named = [task for task in tasks.values() if task.category in objects]
    if verbs and named and not any(task.kind in verbs for task in named):
        raise TaskError(
            f"no task matches {instruction!r}: it asks to {' or '.join(sorted(verbs))}, but the tasks "
            f"for the object(s) it names are {sorted(task.name for task in named)}"
        )
    best, best_score = None, -1.0
    for task in named:
        if verbs and task.kind not in verbs:
            continue
        texts = [set(_words(text)) for text in (task.name, *task.paraphrases)]
        overlap = max(len(t & set(words)) / len(t | set(words)) for t in texts)
        if overlap > best_score:
            best, best_score = task, overlap
    if best is None:
        raise TaskError(
            f"no task matches {instruction!r}: it names none of the objects "
            f"{sorted({t.category for t in tasks.values()})}; valid tasks are {sorted(tasks)}"
        )
    return best
