"""RAM end to end on unseen evaluation objects, one open and one pickup task: a memory collected by the
expert, RAM's perception in the loop, and the episode's verdict and stage diagnostics."""

import pytest

from ram_drake.control.grasp_planner import GraspPlannerConfig
from ram_drake.evaluation.collect import collect_demonstrations
from ram_drake.evaluation.episode import run_task_episode
from ram_drake.memory.store import MemoryStore

pytestmark = pytest.mark.slow

TASKS = ["open the drawer", "pickup the mug"]


@pytest.fixture(scope="module")
def perception(tmp_path_factory):
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.pipeline import RamPerception

    store = MemoryStore.open(tmp_path_factory.mktemp("ram") / "memory", create=True)
    outcomes = collect_demonstrations(store, TASKS, 1, workers=2)
    assert all(outcome.record_id for outcome in outcomes), [outcome.reason for outcome in outcomes]
    return RamPerception(store, make_backend("default"))


@pytest.mark.parametrize(("task", "seed"), [("open the drawer", 1), ("pickup the mug", 0)])
def test_ram_succeeds_with_its_contact_near_the_part_and_its_direction_right(perception, task, seed):
    result = run_task_episode(task, seed=seed, affordance="ram", perception=perception)
    assert result.split == "evaluation"
    lifting = result.diagnostics.perception.lifting
    assert result.diagnostics.perception.retrieval.task_match
    if task == "open the drawer":
        assert lifting.contact_on_part, lifting
    else:
        # One demonstration's contact at the handle of a mug whose handle faces elsewhere lands on the
        # body beside it (2-5 cm from the handle's box, on-part meaning 2 cm): the grasp search
        # widening around c3D (GraspPlannerConfig.max_contact_distance) must find a grasp that lifts it.
        assert lifting.contact_to_part_m <= GraspPlannerConfig().max_contact_distance, lifting
    assert lifting.direction_error_deg <= 30.0, lifting
    assert result.success, (result.simulation, result.monitor)
    assert result.diagnostics.failed_stage is None
