"""Run one task-suite episode: the task's objects in the default scene, an affordance, the control stack.

    result = run_task_episode("open the drawer", seed=0, affordance="oracle")
    result.success         # the task's own success predicate
    result.to_dict()       # its JSON form (result.json, `ram-drake simulate --json`)

Affordance sources: "oracle" (simulation-only ground truth: the handle's centre and the joint's
motion; an upper bound), "ram" (RAM's perception on camera0's images with a memory), "oneshot"
(RAM's transfer from one demonstration, retrieval skipped: perception.oneshot), or the benchmark's
baselines "roboabc" and "random" (ram_drake.evaluation.baselines), which perceive the same images
through the same system with another perception object. The
post-contact motion's length and whether the hand lets go afterwards depend on the kind of task
(open / close: pull or push, then release and retreat; pickup: lift and hold), never on the object.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram

from ram_drake.control.sequencing import SequencerConfig
from ram_drake.evaluation.diagnostics import (
    EpisodeDiagnostics,
    PerceptionDiagnostics,
    capture_scene_truth,
    episode_diagnostics,
    write_diagnostics_panel,
)
from ram_drake.messages import WorldAffordance, contact_for_task_kind
from ram_drake.station.scenario import (
    JointFriction,
    Scenario,
    camera_intrinsics,
    camera_pose_in_world,
    load_scenario,
    save_scenario,
)
from ram_drake.systems.episode import (
    EpisodeConfig,
    EpisodeResult,
    build_episode_diagram,
    make_simulator,
    run_episode,
)
from ram_drake.systems.oracle import OracleAffordanceSystem, OracleTarget
from ram_drake.tasks.episode import Episode
from ram_drake.tasks.registry import Task
from ram_drake.tasks.success import MonitorSummary
from ram_drake.tasks.user_tasks import find_task

DEFAULT_SCENARIO_FILE = Path(__file__).resolve().parents[2] / "diagrams" / "default.yaml"
AFFORDANCES = ("oracle", "ram", "oneshot", "roboabc", "random")

# Post-contact motion per kind of task: how far to move along the affordance, whether to let go, and
# for a push (close) how hard: lead * stiffness_along bounds the force (0.03 m * 600 N/m = 18 N). A
# push runs until the door or drawer stops (the stall ends it) rather than for a fixed distance; it
# meets the surface at most at 0.1 m/s; its direction turns only about the vertical (doors here hinge
# vertically) and it is as stiff across the direction as along it: a fingertip on a surface is not
# guided across it the way a grasped handle is (softer, it drifted sideways off drawer fronts: memory
# drawers 0/4 at 100 N/m, 2/4 at 300 N/m, 3/4 at 600 N/m, doors 4/4 at 300 and 600 N/m). A lift
# follows the affordance's direction, stiff across it: a free object guides nothing, and re-estimating
# from the hand's motion bent lifts sideways as a heavy pot swung in the fingers (memory pots: lifted
# 0.25 m along a path that ended 60 deg off the vertical, the pot's centre 0.09 m up). An opening
# pull that stops moving is pulled harder, its lead growing 0.05 m/s up to 0.10 m (30 -> 60 N) until
# it moves again: memory-split cabinets (seeds 15-44) opened 22 -> 25 of 30 from RAM's affordances and
# 27 -> 29 of 30 from the oracle's; a fixed 0.08 m lead opened 26 / 29 of them but let the lighter
# trashcan lids slip out of the hand (18 -> 15 of 20).
POST_CONTACT = {
    "open": SequencerConfig(post_contact_distance=0.40, release_after=True, stalled_lead_rate=0.05),
    "close": SequencerConfig(
        post_contact_distance=0.60,
        release_after=True,
        lead=0.03,
        max_speed=0.1,
        stall_time=1.0,
        turn_about_vertical=True,
        stiffness_across=600.0,
    ),
    "pickup": SequencerConfig(
        post_contact_distance=0.25, release_after=False, reestimate_direction=False, stiffness_across=600.0
    ),
}


def oracle_target(episode: Episode) -> OracleTarget:
    """The oracle's view of the episode's target: the centre of its handle (or graspable part)."""
    target = episode.target
    X_BP = target.handle.X_BP()
    return OracleTarget(
        model_instance=target.model_instance,
        handle_body=target.handle.body,
        p_BC=np.asarray(X_BP.translation()),
        kind=episode.task.kind,
        joint=target.joint.name if target.joint is not None else None,
        handle_size=tuple(target.handle.size),
        R_BP=X_BP.rotation().matrix(),
    )


def instance_labels(plant: MultibodyPlant, model_instance: str) -> list[int]:
    """Render labels of a model instance's bodies (MultibodyPlant labels geometry by body index)."""
    instance = plant.GetModelInstanceByName(model_instance)
    return [int(index) for index in plant.GetBodyIndices(instance)]


@dataclass
class TaskEpisodeRun:
    """A prepared episode: everything an observer may look at while it runs."""

    task: Task
    episode: Episode
    instruction: str
    scenario: Scenario
    diagram: Diagram
    simulator: Simulator
    meshcat: Meshcat | None

    @property
    def context(self) -> Context:
        return self.simulator.get_mutable_context()

    @property
    def station(self) -> Diagram:
        return self.diagram.GetSubsystemByName("station")

    @property
    def plant(self) -> MultibodyPlant:
        return self.station.GetSubsystemByName("plant")

    def station_output(self, name: str):
        """Evaluate a station output port now."""
        return self.station.GetOutputPort(name).Eval(self.station.GetMyContextFromRoot(self.context))

    def sequencer_status(self):
        sequencer = self.diagram.GetSubsystemByName("sequencer")
        return sequencer.GetOutputPort("status").Eval(sequencer.GetMyContextFromRoot(self.context))


Observer = Callable[[float, TaskEpisodeRun], None]


def prepare_task_episode(
    task: str,
    seed: int = 0,
    split: str = "evaluation",
    affordance: str = "oracle",
    scenario: Scenario | None = None,
    perception=None,
    record_meshcat: bool = False,
    task_dir: str | Path | None = None,
) -> TaskEpisodeRun:
    """Build the episode's diagram and simulator, objects in their initial state.

    perception: a ram_drake.perception.pipeline.RamPerception (memory and backend loaded), needed for
    every affordance but "oracle" (for "roboabc" one with the baseline's settings, for "random" a
    baselines.RandomAffordance, for "oneshot" a perception.oneshot.OneShotPerception); reuse one
    across episodes so the memory's features load once.
    task_dir: where user tasks are read from (default: $RAM_DRAKE_TASKS, ram_drake.tasks.user_tasks).
    """
    if affordance not in AFFORDANCES:
        raise ValueError(f"unknown affordance source {affordance!r}; use one of {list(AFFORDANCES)}")
    if affordance != "oracle" and perception is None:
        raise ValueError(
            f"the {affordance} affordance needs its perception (see ram_drake.evaluation.baselines)"
        )
    if affordance == "oneshot":
        from ram_drake.perception.oneshot import OneShotPerception

        if not isinstance(perception, OneShotPerception):
            raise ValueError("the oneshot affordance needs a OneShotPerception (its demonstration)")
    task_ = find_task(task, task_dir)
    episode = task_.make_episode(seed, split)
    scenario = scenario or load_scenario(DEFAULT_SCENARIO_FILE)
    frictions = [JointFriction(*triple) for triple in episode.joint_frictions()]
    scenario = replace(
        scenario,
        directives=list(scenario.directives) + episode.directives,
        joint_frictions=list(scenario.joint_frictions) + frictions,
    )
    config = EpisodeConfig(random_seed=seed, sequencer=POST_CONTACT[task_.kind])
    meshcat = Meshcat(MeshcatParams(host="localhost")) if record_meshcat else None
    source = (
        _oracle_source(episode)
        if affordance == "oracle"
        else _ram_source(episode, task, perception, scenario, config.camera)
    )
    diagram = build_episode_diagram(scenario, source, config, meshcat=meshcat)
    simulator = make_simulator(diagram, scenario)
    run = TaskEpisodeRun(task_, episode, task, scenario, diagram, simulator, meshcat)
    episode.set_initial_state(run.plant, run.plant.GetMyMutableContextFromRoot(run.context))
    return run


def _oracle_source(episode: Episode):
    target = oracle_target(episode)

    def add(builder, station):
        system = builder.AddNamedSystem(
            "oracle", OracleAffordanceSystem(station.GetSubsystemByName("plant"), target)
        )
        builder.Connect(station.GetOutputPort("plant.body_poses"), system.get_input_port())
        return system.GetOutputPort("affordance")

    return add


def _ram_source(episode: Episode, instruction: str, perception, scenario: Scenario, camera: str):
    from ram_drake.systems.perception import LabelSegmenter, RamPerceptionSystem

    config = scenario.cameras[camera]

    def add(builder, station):
        segmenter = LabelSegmenter(
            instance_labels(station.GetSubsystemByName("plant"), episode.target.model_instance)
        )
        system = builder.AddNamedSystem(
            "ram_perception",
            RamPerceptionSystem(
                perception,
                instruction,
                camera_intrinsics(config),
                camera_pose_in_world(config),
                segmenter,
                contact=contact_for_task_kind(episode.task.kind),
            ),
        )
        for image in ("rgb_image", "depth_image", "label_image"):
            builder.Connect(station.GetOutputPort(f"{camera}.{image}"), system.GetInputPort(image))
        return system.GetOutputPort("affordance")

    return add


@dataclass
class TaskEpisodeResult:
    """One task-suite episode's result. The JSON form (to_dict) is made only at the edge: result.json,
    `ram-drake simulate --json`, the benchmark's rows."""

    task: str  # the suite's task name
    instruction: str  # as given (a user task or a phrasing of a suite task)
    seed: int
    split: str
    affordance: str  # the affordance source: oracle, ram, oneshot, roboabc, random
    success: bool  # the task's own success predicate, read from the object's joint
    monitor: MonitorSummary  # the success monitor's: dof_value, dof_unit, criterion, ...
    episode: Episode  # the instance: objects and their poses
    diagnostics: EpisodeDiagnostics  # each stage against the ground truth (evaluation.diagnostics)
    simulation: EpisodeResult  # the sequencer's end, times and torques (systems.episode)
    affordance_world: WorldAffordance | None = None  # the affordance executed (world frame), if any
    demonstration: dict[str, Any] | None = None  # one-shot imitation: the demonstration's source
    outputs: dict[str, str] = field(default_factory=dict)  # files written: name -> path

    @property
    def real_time_factor(self) -> float:
        return self.simulation.real_time_factor

    def to_dict(self) -> dict[str, Any]:
        """The result as plain JSON values (arrays as lists; optional parts only when present)."""
        simulation = self.simulation
        data = {
            "task": self.task,
            "instruction": self.instruction,
            "seed": self.seed,
            "split": self.split,
            "affordance": self.affordance,
            "success": self.success,
            "monitor": self.monitor.to_dict(),
            "episode": self.episode.to_dict(),
            "sequencer": {
                "phase": simulation.phase,
                "reason": simulation.reason,
                "phases": simulation.phases,
            },
            "sim_time_s": simulation.sim_time,
            "wall_time_s": simulation.wall_time,
            "real_time_factor": simulation.real_time_factor,
            "max_abs_torque_nm": simulation.max_abs_torque,
            "max_torque_rate_nm_s": simulation.max_torque_rate,
            "outputs": self.outputs,
        }
        if self.affordance_world is not None:
            used = self.affordance_world
            data["affordance_world"] = {"contact": used.p_WC, "direction": used.direction_W, **used.info}
        if self.demonstration is not None:
            data["demonstration"] = self.demonstration
        data["diagnostics"] = self.diagnostics.to_dict()
        return plain(data)


def plain(value: Any) -> Any:
    """value with numpy arrays and scalars as JSON's lists and numbers."""
    return json.loads(json.dumps(value, default=_plain))


def run_task_episode(
    task: str,
    seed: int = 0,
    split: str = "evaluation",
    affordance: str = "oracle",
    scenario: Scenario | None = None,
    out_dir: str | Path | None = None,
    record_meshcat: bool = False,
    time_limit: float | None = None,
    perception=None,
    observers: tuple[Observer, ...] = (),
    task_dir: str | Path | None = None,
) -> TaskEpisodeResult:
    """Simulate one episode and return its result (also written to out_dir/result.json if given).

    observers are called as observer(t, run) every 0.05 s of simulated time, t = 0 included.
    time_limit: simulated seconds (None: the task's limit). task_dir: as for prepare_task_episode.
    """
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit}")
    run = prepare_task_episode(task, seed, split, affordance, scenario, perception, record_meshcat, task_dir)
    # Ground truth as RAM will see it, for the stage diagnostics after the episode (never fed to RAM).
    truth = capture_scene_truth(run, render=affordance != "oracle")
    monitor = run.episode.make_success_monitor()
    plant_context = run.plant.GetMyContextFromRoot(run.context)

    def watch(t: float) -> bool:
        monitor.update(t, run.plant, plant_context, run.station_output("panda.torque_measured"))
        for observer in observers:
            observer(t, run)
        status = run.sequencer_status()
        settled = status.finished and t - status.history[-1][0] >= run.task.hold_time + 0.5
        return monitor.failed or (status.finished and (monitor.success or settled))

    if run.meshcat is not None:
        run.meshcat.StartRecording()
    watch(0.0)
    simulation = run_episode(
        run.simulator, run.task.time_limit if time_limit is None else time_limit, watch, period=0.05
    )
    status = run.sequencer_status()
    affordance_used = status.affordance
    monitor_summary = monitor.summary()
    result = TaskEpisodeResult(
        task=run.task.name,
        instruction=task,
        seed=seed,
        split=split,
        affordance=affordance,
        success=bool(monitor.success),
        monitor=monitor_summary,
        episode=run.episode,
        simulation=simulation,
        diagnostics=episode_diagnostics(truth, status, bool(monitor.success), monitor_summary.dof_value),
        affordance_world=affordance_used,
        demonstration=perception.demonstration_info() if affordance == "oneshot" else None,
    )
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        perceived = result.diagnostics.perception
        if isinstance(perceived, PerceptionDiagnostics) and affordance_used.info.get("retrieved_record"):
            panel = write_diagnostics_panel(
                out_dir / "perception.png", perception.store, affordance_used.info, truth, perceived
            )
            result.outputs["perception panel"] = str(panel)
        save_scenario(run.scenario, out_dir / "scenario.yaml")
        result.outputs["scenario"] = str(out_dir / "scenario.yaml")
        if run.meshcat is not None:
            run.meshcat.StopRecording()
            run.meshcat.PublishRecording()
            (out_dir / "recording.html").write_text(run.meshcat.StaticHtml())
            result.outputs["meshcat recording"] = str(out_dir / "recording.html")
        result.outputs["result"] = str(out_dir / "result.json")
        (out_dir / "result.json").write_text(json.dumps(result.to_dict(), indent=2))
    return result


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
