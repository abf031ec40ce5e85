"""Automatic data collection: a scripted expert performs tasks while camera0 records, and the robot-data
extractor turns the recordings into memory records exactly as it turns DROID episodes into records.

    ram-drake collect MEMORY --task "open the drawer" --episodes 3          # memory-split objects

The expert is the oracle affordance (privileged object knowledge, allowed only for collecting
demonstrations) driving the same control stack RAM uses. Each episode is recorded as a DROID-like
robot episode (ram_drake.memory.sources.robot): camera frames, intrinsics and extrinsics, the
end-effector position and gripper closedness per step, the instruction, the object's mask from the
simulator's label image (a segmenter's job on real data) and the robot's mask (to find an unobscured
first frame). Only episodes the expert completed become records.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ram_drake import panda
from ram_drake.evaluation.episode import TaskEpisodeRun, find_task, instance_labels, run_task_episode
from ram_drake.geometry import object_crop
from ram_drake.memory.record import CameraInfo
from ram_drake.memory.sources.extraction import ExtractedRecord, SourceDataError, waypoints_until_image_exit
from ram_drake.memory.sources.robot import RobotEpisode, extract_robot_record, save_robot_episode
from ram_drake.memory.store import MemoryStore
from ram_drake.station.scenario import Scenario, camera_intrinsics, camera_pose_in_world
from ram_drake.systems.perception import OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE

ROBOT_INSTANCES = ("panda", "hand")


class EpisodeRecorder:
    """An episode observer sampling camera0 and the robot every `period` seconds of simulated time."""

    def __init__(self, camera: str = "camera0", period: float = 0.2):
        self.camera = camera
        self.period = period
        self.frames: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.p_WE: list[np.ndarray] = []
        self.gripper: list[float] = []
        self._next = 0.0
        self._episode_facts: dict | None = None

    def __call__(self, t: float, run: TaskEpisodeRun) -> None:
        if t + 1e-9 < self._next:
            return
        self._next += self.period
        if self._episode_facts is None:
            self._episode_facts = self._facts(run)
        self.frames.append(np.asarray(run.station_output(f"{self.camera}.rgb_image").data)[:, :, :3].copy())
        self.labels.append(np.asarray(run.station_output(f"{self.camera}.label_image").data)[:, :, 0].copy())
        plant = run.plant
        plant_context = plant.GetMyContextFromRoot(run.context)
        # Proprioception: the TCP from the measured joints (what DROID logs as the end-effector).
        self.p_WE.append(
            plant.GetFrameByName("panda_tcp").CalcPoseInWorld(plant_context).translation().copy()
        )
        sequencer = run.diagram.GetSubsystemByName("sequencer")
        width_commanded = sequencer.GetOutputPort("hand.position_commanded").Eval(
            sequencer.GetMyContextFromRoot(run.context)
        )[0]
        self.gripper.append(1.0 - width_commanded / panda.HAND_OPENING_MAX)

    def _facts(self, run: TaskEpisodeRun) -> dict:
        config = run.scenario.cameras[self.camera]
        plant = run.plant
        return {
            "K": camera_intrinsics(config).K,
            "X_WC": camera_pose_in_world(config),
            "robot_labels": [label for name in ROBOT_INSTANCES for label in instance_labels(plant, name)],
            "target_labels": instance_labels(plant, run.episode.target.model_instance),
            "instruction": run.instruction,
            "task": run.task.name,
            "object_name": run.task.category,
        }

    def robot_episode(self) -> RobotEpisode:
        """The recording as a DROID-like robot episode."""
        if self._episode_facts is None:
            raise SourceDataError("nothing was recorded: the recorder never ran")
        facts = self._episode_facts
        labels = np.stack(self.labels)
        return RobotEpisode(
            rgb=np.stack(self.frames),
            K=facts["K"],
            X_WC=facts["X_WC"],
            p_WE=np.stack(self.p_WE),
            gripper=np.asarray(self.gripper),
            object_mask=np.isin(labels, facts["target_labels"]),
            instruction=facts["instruction"],
            task=facts["task"],
            object_name=facts["object_name"],
            robot_mask=np.isin(labels, facts["robot_labels"]),
        )


def object_centric(record: ExtractedRecord) -> ExtractedRecord:
    """The record cut to the object-centric view RAM perceives in (systems.perception's crop):
    image, mask, waypoints and camera intrinsics in the crop's pixels; the trajectory ends where it
    leaves the crop."""
    crop = object_crop(record.mask, OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE)
    waypoints = waypoints_until_image_exit(crop.to_crop(record.waypoints), crop.width, crop.height)
    if len(waypoints) < 2:
        raise SourceDataError("the post-contact trajectory leaves the object-centric crop at once")
    camera = record.camera
    if camera is not None:
        camera = CameraInfo(crop.intrinsics(camera.intrinsics), camera.X_WC)
    provenance = dict(record.provenance, crop={"u0": crop.u0, "v0": crop.v0, "scale": list(crop.scale)})
    return replace(
        record,
        image=crop.apply(record.image),
        mask=crop.apply(record.mask, nearest=True),
        waypoints=waypoints,
        camera=camera,
        provenance=provenance,
    )


@dataclass
class CollectionOutcome:
    task: str
    seed: int
    record_id: str | None = None
    reason: str = ""  # why no record was added
    episode_file: str | None = None
    extra: dict = field(default_factory=dict)


def collect_demonstrations(
    store: MemoryStore,
    tasks: Iterable[str],
    episodes_per_task: int,
    split: str = "memory",
    first_seed: int = 0,
    scenario: Scenario | None = None,
    episodes_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[CollectionOutcome]:
    """Run the scripted expert on `split` objects and append a record per completed episode.

    episodes_dir: also keep each recording as a robot-episode .npz there (for add-robot or sharing).
    Episodes already in the store (by their episode name in the records' provenance) are skipped, so
    an interrupted collection resumes where it stopped.
    """
    tasks = [find_task(task).name for task in tasks]
    total = len(tasks) * episodes_per_task
    collected = {record.provenance.get("episode"): record.record_id for record in store.records()}
    outcomes: list[CollectionOutcome] = []
    for task in tasks:
        for seed in range(first_seed, first_seed + episodes_per_task):
            name = f"{task.replace(' ', '_')}_{split}_{seed:03d}"
            if name in collected:  # collected by an earlier run: collection resumes where it stopped
                outcomes.append(CollectionOutcome(task, seed, collected[name], reason="already collected"))
                if progress is not None:
                    progress(f"[{len(outcomes)}/{total}] {name}: already in the memory as {collected[name]}")
                continue
            recorder = EpisodeRecorder()
            result = run_task_episode(task, seed=seed, split=split, scenario=scenario, observers=(recorder,))
            outcome = CollectionOutcome(task, seed)
            if not result["success"]:
                outcome.reason = (
                    f"the expert failed ({result['sequencer']['reason'] or result['monitor']['criterion']})"
                )
            else:
                try:
                    episode = recorder.robot_episode()
                    if episodes_dir is not None:
                        path = Path(episodes_dir) / f"{name}.npz"
                        path.parent.mkdir(parents=True, exist_ok=True)
                        save_robot_episode(path, episode)
                        outcome.episode_file = str(path)
                    record = object_centric(extract_robot_record(episode, episode_name=name))
                    record.provenance.update(
                        {"collected_by": "ram-drake collect", "split": split, "seed": seed}
                    )
                    outcome.record_id = record.append_to(store).record_id
                except SourceDataError as error:
                    outcome.reason = f"extraction: {error}"
            outcomes.append(outcome)
            if progress is not None:
                done = f"added {outcome.record_id}" if outcome.record_id else f"skipped: {outcome.reason}"
                progress(f"[{len(outcomes)}/{total}] {name}: {done}")
    return outcomes
