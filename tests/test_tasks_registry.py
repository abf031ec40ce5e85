"""The task registry: the paper's 13 tasks, their thresholds, instance splits and instruction matching."""

import json

import pytest

from ram_drake.tasks.objects.library import CATEGORIES, ObjectLibraryError, sample_parameters
from ram_drake.tasks.registry import TASKS, TaskError, get_task, resolve_task

PAPER_TASKS = [
    "open the drawer",
    "close the drawer",
    "open the cabinet",
    "close the cabinet",
    "open the microwave",
    "close the microwave",
    "open the dishwasher",
    "open the refrigerator",
    "open the trashcan",
    "pickup the pot",
    "pickup the mug",
    "pickup the bowl",
    "pickup the bottle",
]


def test_the_registry_holds_the_papers_13_tasks():
    assert list(TASKS) == PAPER_TASKS
    for name, task in TASKS.items():
        assert task.name == name and name.endswith(task.category)
        assert name.startswith(task.kind)
        assert len(task.paraphrases) >= 2 and task.time_limit > 0


def test_thresholds_are_at_least_as_strict_as_the_issue_demands():
    assert (get_task("open the drawer").success_threshold, get_task("open the drawer").threshold_unit) == (
        0.15,
        "m",
    )
    for name in ("open the cabinet", "open the microwave", "open the dishwasher", "open the refrigerator"):
        assert get_task(name).threshold_unit == "deg" and get_task(name).success_threshold >= 45.0
    assert get_task("open the trashcan").success_threshold >= 30.0
    for task in TASKS.values():
        if task.kind == "close":
            assert task.threshold_unit == "fraction" and task.success_threshold <= 0.05
            assert task.initial_open_fraction == (0.5, 0.9)
        elif task.kind == "pickup":
            assert (task.success_threshold, task.threshold_unit, task.hold_time) == (0.10, "m", 1.0)
            assert task.num_distractors == (2, 3)
        else:
            assert task.initial_open_fraction == (0.0, 0.0)


def test_unknown_task_names_list_the_valid_ones():
    with pytest.raises(TaskError, match="open the drawer"):
        get_task("open the door")


@pytest.mark.parametrize(
    ("instruction", "expected"),
    [
        ("please open the drawer to find utensils", "open the drawer"),
        ("Close the microwave door, please", "close the microwave"),
        ("shut the cupboard", "close the cabinet"),
        ("open the fridge", "open the refrigerator"),
        ("lift the trash can lid", "open the trashcan"),
        ("could you pick up the blue mug", "pickup the mug"),
        ("grab the bottles", "pickup the bottle"),
        ("push the drawers shut", "close the drawer"),
        ("pickup the pot", "pickup the pot"),
        ("open the fridge's door", "open the refrigerator"),
        ("pick-up the mug", "pickup the mug"),
        ("open drawer 2", "open the drawer"),
    ],
)
def test_free_instructions_resolve_to_their_task(instruction, expected):
    assert resolve_task(instruction).name == expected


def test_one_tokeniser_reads_instructions_for_tasks_objects_and_parsing():
    from ram_drake.instructions import instruction_words
    from ram_drake.memory.object_names import object_name_from_task
    from ram_drake.perception.retrieval import parse_instruction

    text = "Please, open the fridge's top-drawer 2, then close it"
    assert instruction_words(text) == [
        "please",
        "open",
        "the",
        "fridge's",
        "top-drawer",
        "2",
        "then",
        "close",
        "it",
    ]
    assert instruction_words(text, commas=True).count(",") == 2
    assert object_name_from_task("open the fridge's top-drawer 2") == "fridge's top-drawer 2"
    assert parse_instruction(text).task == "open the fridge's top-drawer 2"
    assert resolve_task(text).name == "open the drawer"  # the fridge's drawer is the object


def test_an_instruction_naming_no_known_object_is_an_error():
    with pytest.raises(TaskError, match="names none of the objects"):
        resolve_task("fold the laundry")


def test_memory_and_evaluation_instances_are_disjoint():
    for task in TASKS.values():
        memory, evaluation = task.instances("memory"), task.instances("evaluation")
        assert len(evaluation) >= 5 and len(memory) >= 5
        assert not set(memory) & set(evaluation)
    for category in CATEGORIES:
        task = next(t for t in TASKS.values() if t.category == category)
        memory = {
            json.dumps(sample_parameters(category, s), sort_keys=True) for s in task.instances("memory")
        }
        evaluation = {
            json.dumps(sample_parameters(category, s), sort_keys=True) for s in task.instances("evaluation")
        }
        assert len(memory) == len(task.instances("memory"))  # every instance is a different object
        assert not memory & evaluation


def test_instance_parameters_are_deterministic_per_seed():
    for category in CATEGORIES:
        assert sample_parameters(category, 7) == sample_parameters(category, 7)
        assert sample_parameters(category, 7) != sample_parameters(category, 8)


def test_instances_vary_handles_hinges_and_drawer_counts():
    drawers = [sample_parameters("drawer", s) for s in range(10)]
    assert {d["num_drawers"] for d in drawers} == {1, 2, 3}
    assert {d["handle"] for d in drawers} == {"bar", "knob"}
    assert {sample_parameters("cabinet", s)["hinge"] for s in range(10)} == {"left", "right"}
    assert {sample_parameters("cabinet", s)["handle"] for s in range(10)} == {"bar", "knob"}


def test_unknown_categories_and_splits_are_errors():
    with pytest.raises(ObjectLibraryError, match="microwave"):
        sample_parameters("toaster", 0)
    with pytest.raises(TaskError, match="evaluation"):
        get_task("open the drawer").instances("training")


@pytest.mark.parametrize(
    ("instruction", "expected"),
    [
        ("close the fridge", ["open the refrigerator"]),
        ("close the dishwasher", ["open the dishwasher"]),
        ("shut the trash can", ["open the trashcan"]),
        ("open the mug", ["pickup the mug"]),
    ],
)
def test_an_instruction_whose_verb_no_task_of_its_object_does_is_an_error(instruction, expected):
    # Once any task of the object named sufficed: the robot then did the opposite of what was asked.
    with pytest.raises(TaskError, match="tasks for the object") as error:
        resolve_task(instruction)
    for name in expected:
        assert name in str(error.value)


def test_the_verb_picks_among_an_objects_tasks():
    assert resolve_task("close the drawer to tidy up").name == "close the drawer"
    assert resolve_task("open the cabinet door").name == "open the cabinet"
    assert resolve_task("lift the bin lid").name == "open the trashcan"  # no verb word: the object decides
