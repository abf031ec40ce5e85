"""Results without simulating: a task-suite episode's (the benchmark's bookkeeping tests) and a
collection's (the collect command's report)."""

import numpy as np

from ram_drake.evaluation.collect import CollectionOutcome
from ram_drake.evaluation.diagnostics import EpisodeDiagnostics
from ram_drake.evaluation.episode import TaskEpisodeResult
from ram_drake.systems.episode import EpisodeResult
from ram_drake.tasks.success import MonitorSummary
from tests.doubles.diagnostics import executed, perceived_stages


def fake_result(task, seed, split, affordance, success, dtm=None, stage=None) -> TaskEpisodeResult:
    """A run_task_episode result with what the benchmark keeps of it: success, a DTM, a failed stage."""
    perception = (
        None if dtm is None else perceived_stages(dtm_ok=dtm <= 5.0, lifted=False, dtm=dtm, task=task)
    )
    execution = executed(success=success)
    simulation = EpisodeResult(True, "done", "", 1.0, 1.0, [], [0.0] * 7, [0.0] * 7)
    monitor = MonitorSummary(success, False, None, 0.0, 0.0, "m", None, None, 1.0, ">= 0.1 m")
    return TaskEpisodeResult(
        task=task,
        instruction=task,
        seed=seed,
        split=split,
        affordance=affordance,
        success=success,
        monitor=monitor,
        episode=None,  # the benchmark never reads the instance
        diagnostics=EpisodeDiagnostics(perception, execution, None if success else (stage or "motion")),
        simulation=simulation,
    )


def fake_collection(store, tasks, episodes, **kwargs):
    """Two drawer episodes (one added as a record) and two failed cabinet episodes."""
    image = np.zeros((32, 32, 3), dtype=np.uint8)
    mask = np.zeros((32, 32), dtype=bool)
    mask[8:24, 8:24] = True
    record = store.append(
        task="open the drawer",
        object_name="drawer",
        source="robot",
        waypoints=np.array([[10.0, 10.0], [12.0, 20.0]]),
        image=image,
        mask=mask,
    )
    return [
        CollectionOutcome("open the drawer", 0, record.record_id),
        CollectionOutcome("open the drawer", 1, reason="the expert failed (stalled)"),
        CollectionOutcome("close the cabinet", 0, reason="the expert failed (lost the grasp)"),
        CollectionOutcome("close the cabinet", 1, reason="the expert failed (lost the grasp)"),
    ]
