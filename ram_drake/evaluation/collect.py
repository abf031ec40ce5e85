"""Automatic data collection: episodes run while camera0 and the robot are recorded; the successful
ones are kept as DROID-like robot episodes and turned into memory records exactly as DROID episodes
are turned into records.

    ram-drake collect MEMORY --task "open the drawer" --episodes 3          # memory-split objects
    ram-drake collect --affordance ram --perception-memory MEM --keep-episodes EPISODES

Two drivers. The scripted expert ("oracle": privileged object knowledge, allowed only for collecting
demonstrations) builds memories. RAM itself ("ram": its perception over another memory, the paper's
automatic data collection) gathers its own successful episodes, for policy learning
(`ram-drake export lerobot`) and optionally as further records. Both drive the same control stack.
Each episode is recorded as a robot episode (ram_drake.memory.sources.robot): camera frames,
intrinsics and extrinsics, the end-effector position and gripper closedness, the measured joint
positions and velocities, the commanded and the external joint torques and the hand's opening per
step, the instruction, the object's mask from the simulator's label image (a segmenter's job on real
data) and the robot's mask (to find an unobscured first frame). Only successful episodes are kept.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ram_drake import panda
from ram_drake.evaluation.episode import TaskEpisodeRun, find_task, instance_labels, run_task_episode
from ram_drake.evaluation.executors import PerceptionSpec, run_jobs, worker_perception
from ram_drake.geometry import object_crop
from ram_drake.memory.record import CameraInfo
from ram_drake.memory.sources.extraction import ExtractedRecord, SourceDataError, waypoints_until_image_exit
from ram_drake.memory.sources.robot import (
    RobotEpisode,
    extract_robot_record,
    load_robot_episode,
    save_robot_episode,
)
from ram_drake.memory.store import MemoryStore
from ram_drake.station.scenario import Scenario, camera_intrinsics, camera_pose_in_world
from ram_drake.systems.perception import OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE
from ram_drake.tasks.registry import Task, TaskError

ROBOT_INSTANCES = ("panda", "hand")


class EpisodeRecorder:
    """An episode observer sampling camera0 and the robot every `period` seconds of simulated time.

    Per sample: the camera's colour and label images, the TCP position (from the measured joints),
    the commanded gripper closedness, the measured joint positions and velocities
    (panda.state_estimated), the torques the controller commands (panda.torque_commanded), the
    external joint torques (panda.torque_external: where a push touches) and the measured hand
    opening (hand.state_measured).
    """

    def __init__(self, camera: str = "camera0", period: float = 0.2):
        if period <= 0:
            raise ValueError(f"the recording period must be positive, got {period} s")
        self.camera = camera
        self.period = period
        self.frames: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.times: list[float] = []
        self.p_WE: list[np.ndarray] = []
        self.gripper: list[float] = []
        self.q: list[np.ndarray] = []
        self.dq: list[np.ndarray] = []
        self.tau_commanded: list[np.ndarray] = []
        self.hand_width: list[float] = []
        self.tau_external: list[np.ndarray] = []
        self._next = 0.0
        self._episode_facts: dict | None = None

    def __call__(self, t: float, run: TaskEpisodeRun) -> None:
        if t + 1e-9 < self._next:
            return
        self._next += self.period
        if self._episode_facts is None:
            self._episode_facts = self._facts(run)
        self.times.append(t)
        self.frames.append(np.asarray(run.station_output(f"{self.camera}.rgb_image").data)[:, :, :3].copy())
        self.labels.append(np.asarray(run.station_output(f"{self.camera}.label_image").data)[:, :, 0].copy())
        plant = run.plant
        plant_context = plant.GetMyContextFromRoot(run.context)
        # Proprioception: the TCP from the measured joints (what DROID logs as the end-effector).
        self.p_WE.append(
            plant.GetFrameByName("panda_tcp").CalcPoseInWorld(plant_context).translation().copy()
        )
        state = np.array(run.station_output("panda.state_estimated"), dtype=float)
        self.q.append(state[: panda.NUM_JOINTS])
        self.dq.append(state[panda.NUM_JOINTS :])
        self.hand_width.append(float(run.station_output("hand.state_measured")[0]))
        self.tau_external.append(np.array(run.station_output("panda.torque_external"), dtype=float))
        controller = run.diagram.GetSubsystemByName("controller")
        self.tau_commanded.append(
            np.array(
                controller.GetOutputPort("panda.torque_commanded").Eval(
                    controller.GetMyContextFromRoot(run.context)
                ),
                dtype=float,
            )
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
            time=np.asarray(self.times),
            q=np.stack(self.q),
            dq=np.stack(self.dq),
            tau_commanded=np.stack(self.tau_commanded),
            hand_width=np.asarray(self.hand_width),
            tau_external=np.stack(self.tau_external),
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
    reason: str = ""  # why no record was added (or, without a store, why no episode was kept)
    episode_file: str | None = None
    extra: dict = field(default_factory=dict)


COLLECTORS = ("oracle", "ram")


def episode_name(task: str, split: str, seed: int, affordance: str = "oracle") -> str:
    """The name of a collected episode (its file stem and its records' provenance "episode")."""
    name = f"{task.replace(' ', '_')}_{split}_{seed:03d}"
    return name if affordance == "oracle" else f"{name}_{affordance}"


@dataclass(frozen=True)
class RecordingJob:
    """One collection episode, in a form a worker process can receive: run it with an
    EpisodeRecorder and, if it succeeds, save the recording as a robot episode at `path`."""

    task: str
    seed: int
    split: str
    affordance: str
    path: str
    record_period: float = 0.2
    perception: PerceptionSpec | None = None
    scenario: Scenario | None = None
    task_dir: str | Path | None = None


@dataclass(frozen=True)
class RecordingResult:
    """How a RecordingJob ended: success (its recording saved at job.path), else why not."""

    success: bool
    reason: str = ""


def record_episode(job: RecordingJob, perception=None) -> RecordingResult:
    """Run a RecordingJob (perception: a RamPerception already built here, else the worker's own from
    job.perception)."""
    recorder = EpisodeRecorder(period=job.record_period)
    if perception is None and job.perception is not None:
        perception = worker_perception(job.perception)
    result = run_task_episode(
        job.task,
        seed=job.seed,
        split=job.split,
        affordance=job.affordance,
        scenario=job.scenario,
        perception=perception,
        observers=(recorder,),
        task_dir=job.task_dir,
    )
    if not result.success:
        return RecordingResult(False, result.simulation.reason or result.monitor.criterion)
    path = Path(job.path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_robot_episode(path, recorder.robot_episode())
    return RecordingResult(True)


def collect_demonstrations(
    store: MemoryStore | None,
    tasks: Iterable[str],
    episodes_per_task: int,
    split: str = "memory",
    first_seed: int = 0,
    scenario: Scenario | None = None,
    episodes_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    affordance: str = "oracle",
    perception=None,
    record_period: float = 0.2,
    workers: int = 1,
    perception_spec: PerceptionSpec | None = None,
    task_dir: str | Path | None = None,
) -> list[CollectionOutcome]:
    """Run episodes on `split` objects and keep the successful ones: a record appended to `store` (if
    given) and a robot-episode .npz in `episodes_dir` (if given; for add-robot, sharing or
    `ram-drake export lerobot`).

    affordance: "oracle" (the scripted expert) or "ram" (RAM's own perception: `perception`, a
    RamPerception over another memory, reused across episodes).
    record_period: seconds of simulated time between recorded samples.
    workers: episodes run at once in worker processes (ram_drake.evaluation.executors); with RAM they
    build their perception from perception_spec. Records are appended in task and seed order whatever
    the workers' order, so the memory is the same for any worker count.
    task_dir: where user tasks are read from (default: $RAM_DRAKE_TASKS, ram_drake.tasks.user_tasks).
    Collection resumes where it stopped: an episode already in the store (by the episode name in its
    records' provenance) is skipped, and one already in episodes_dir is read back instead of run again.
    """
    if affordance not in COLLECTORS:
        raise ValueError(f"unknown collector {affordance!r}; use one of {list(COLLECTORS)}")
    if store is None and episodes_dir is None:
        raise ValueError("collecting needs a memory store or an episodes directory to keep what succeeds")
    if affordance == "ram" and perception is None and perception_spec is None:
        raise ValueError("collecting with RAM needs its perception (a memory and a feature backend)")
    if affordance == "ram" and workers > 1 and perception_spec is None:
        raise ValueError("collecting with RAM in worker processes needs a perception_spec to build it from")
    tasks = [task.name for task in collection_tasks(tasks, split, task_dir)]
    collected = {} if store is None else {r.provenance.get("episode"): r.record_id for r in store.records()}
    with tempfile.TemporaryDirectory(prefix="ram-drake-collect-") as scratch:
        outcomes, jobs = [], {}
        for task in tasks:
            for seed in range(first_seed, first_seed + episodes_per_task):
                name = episode_name(task, split, seed, affordance)
                outcome = CollectionOutcome(task, seed)
                path = None if episodes_dir is None else Path(episodes_dir) / f"{name}.npz"
                if path is not None and path.is_file():
                    outcome.episode_file = str(path)
                elif name not in collected:
                    spec = perception_spec if affordance == "ram" else None
                    target = path if path is not None else Path(scratch) / f"{name}.npz"
                    jobs[len(outcomes)] = RecordingJob(
                        task, seed, split, affordance, str(target), record_period, spec, scenario, task_dir
                    )
                outcomes.append(outcome)
        driver = "the expert" if affordance == "oracle" else "RAM"
        finished: dict[int, RecordingResult] = {}
        reported = 0

        def report_ready() -> None:
            """Records and progress lines for every outcome whose episode (if any) has finished, in order."""
            nonlocal reported
            while reported < len(outcomes) and (reported not in jobs or reported in finished):
                index, outcome = reported, outcomes[reported]
                name = episode_name(outcome.task, split, outcome.seed, affordance)
                if index in jobs:
                    done = _finish_episode(
                        store, jobs[index], finished.pop(index), episodes_dir, name, driver, outcome
                    )
                elif name in collected:  # collected by an earlier run: collection resumes where it stopped
                    outcome.record_id, outcome.reason = collected[name], "already collected"
                    done = f"already in the memory as {collected[name]}"
                else:
                    done = "recorded earlier"
                    if store is not None:
                        episode = load_robot_episode(outcome.episode_file)
                        _add_record(store, episode, name, split, outcome.seed, affordance, outcome)
                        done += f"; {_outcome_text(outcome)}"
                reported += 1
                if progress is not None:
                    progress(f"[{reported}/{len(outcomes)}] {name}: {done}")

        report_ready()
        if workers == 1:
            for index, job in jobs.items():
                finished[index] = record_episode(job, perception)
                report_ready()
        else:
            index_of = {id(job): index for index, job in jobs.items()}
            for job, result in run_jobs(list(jobs.values()), workers, run=record_episode):
                finished[index_of[id(job)]] = result
                report_ready()
    return outcomes


def _finish_episode(
    store: MemoryStore | None,
    job: RecordingJob,
    result: RecordingResult,
    episodes_dir: str | Path | None,
    name: str,
    driver: str,
    outcome: CollectionOutcome,
) -> str:
    """Turn a finished RecordingJob into the outcome (and a record); the progress text."""
    if not result.success:
        outcome.reason = f"{driver} failed ({result.reason})"
        return _outcome_text(outcome)
    if episodes_dir is not None:
        outcome.episode_file = job.path
    if store is not None:
        episode = load_robot_episode(job.path)
        _add_record(store, episode, name, job.split, job.seed, job.affordance, outcome)
    return _outcome_text(outcome)


def collection_tasks(names: Iterable[str], split: str, task_dir: str | Path | None = None) -> list[Task]:
    """The tasks to collect, each with objects in `split`; TaskError names those without (a user
    task's object is an evaluation instance only)."""
    tasks = [find_task(name, task_dir) for name in names]
    empty = [task.name for task in tasks if not task.instances(split)]
    if empty:
        raise TaskError(
            f"tasks {empty} have no {split}-split objects to collect on (a user task's object is for "
            "evaluation only): collect them with --split evaluation"
        )
    return tasks


def _add_record(
    store: MemoryStore,
    episode: RobotEpisode,
    name: str,
    split: str,
    seed: int,
    affordance: str,
    outcome: CollectionOutcome,
) -> None:
    try:
        record = object_centric(extract_robot_record(episode, episode_name=name))
    except SourceDataError as error:
        outcome.reason = f"extraction: {error}"
        return
    record.provenance.update(
        {"collected_by": "ram-drake collect", "split": split, "seed": seed, "affordance": affordance}
    )
    outcome.record_id = record.append_to(store).record_id


def _outcome_text(outcome: CollectionOutcome) -> str:
    if outcome.record_id is not None:
        return f"added {outcome.record_id}"
    if outcome.episode_file is not None and not outcome.reason:
        return f"kept {outcome.episode_file}"
    return f"skipped: {outcome.reason}"
