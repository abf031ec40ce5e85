"""Run one task-suite episode: the task's objects in the default scene, an affordance, the control stack.

    result = run_task_episode("open the drawer", seed=0, affordance="oracle")
    result["success"]      # the task's own success predicate

The post-contact motion's length and whether the hand lets go afterwards depend on the kind of task
(open / close: pull or push, then release and retreat; pickup: lift and hold), never on the object.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from ram_drake.station.scenario import JointFriction, Scenario, load_scenario, save_scenario
from ram_drake.systems.episode import EpisodeConfig, build_episode_diagram, make_simulator, run_episode
from ram_drake.systems.oracle import OracleAffordanceSystem, OracleTarget
from ram_drake.systems.sequencer import SequencerConfig
from ram_drake.tasks.episode import Episode
from ram_drake.tasks.registry import Task, TaskError, get_task, resolve_task

DEFAULT_SCENARIO_FILE = Path(__file__).resolve().parents[2] / "diagrams" / "default.yaml"
AFFORDANCES = ("oracle",)

# Post-contact motion per kind of task: how far to move along the affordance, and whether to let go.
POST_CONTACT = {
    "open": SequencerConfig(post_contact_distance=0.30, release_after=True),
    "close": SequencerConfig(post_contact_distance=0.30, release_after=True),
    "pickup": SequencerConfig(post_contact_distance=0.25, release_after=False),
}


def find_task(name_or_instruction: str) -> Task:
    """A task by its name, or the task a free instruction asks for."""
    try:
        return get_task(name_or_instruction)
    except TaskError:
        return resolve_task(name_or_instruction)


def episode_scenario(episode: Episode, scenario: Scenario) -> Scenario:
    """The scenario with the episode's objects added."""
    return replace(scenario, directives=list(scenario.directives) + episode.directives)


def oracle_target(episode: Episode) -> OracleTarget:
    """The oracle's view of the episode's target: the centre of its handle (or graspable part)."""
    target = episode.target
    return OracleTarget(
        model_instance=target.model_instance,
        handle_body=target.handle.body,
        p_BC=np.asarray(target.handle.X_BP().translation()),
        kind=episode.task.kind,
        joint=target.joint.name if target.joint is not None else None,
    )


def run_task_episode(
    task: str,
    seed: int = 0,
    split: str = "evaluation",
    affordance: str = "oracle",
    scenario: Scenario | None = None,
    out_dir: str | Path | None = None,
    record_meshcat: bool = False,
    time_limit: float | None = None,
) -> dict[str, Any]:
    """Simulate one episode and return its result (also written to out_dir/result.json if given)."""
    if affordance not in AFFORDANCES:
        raise ValueError(f"unknown affordance source {affordance!r}; use one of {list(AFFORDANCES)}")
    task_ = find_task(task)
    episode = task_.make_episode(seed, split)
    scenario = episode_scenario(episode, scenario or load_scenario(DEFAULT_SCENARIO_FILE))
    frictions = [JointFriction(*triple) for triple in episode.joint_frictions()]
    scenario = replace(scenario, joint_frictions=list(scenario.joint_frictions) + frictions)
    config = EpisodeConfig(random_seed=seed, sequencer=POST_CONTACT[task_.kind])
    meshcat = Meshcat(MeshcatParams(host="localhost")) if record_meshcat else None
    target = oracle_target(episode)

    def oracle(builder, station):
        system = builder.AddNamedSystem(
            "oracle", OracleAffordanceSystem(station.GetSubsystemByName("plant"), target)
        )
        builder.Connect(station.GetOutputPort("plant.body_poses"), system.get_input_port())
        return system.GetOutputPort("affordance")

    diagram = build_episode_diagram(scenario, oracle, config, meshcat=meshcat)
    simulator = make_simulator(diagram, scenario)
    station = diagram.GetSubsystemByName("station")
    plant = station.GetSubsystemByName("plant")
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    station_context = station.GetMyContextFromRoot(context)
    episode.set_initial_state(plant, plant_context)
    monitor = episode.make_success_monitor()
    sequencer = diagram.GetSubsystemByName("sequencer")
    torque = station.GetOutputPort("panda.torque_measured")

    def watch(t: float) -> bool:
        monitor.update(t, plant, plant_context, torque.Eval(station_context))
        status = sequencer.GetOutputPort("status").Eval(sequencer.GetMyContextFromRoot(context))
        settled = status.finished and t - status.history[-1][0] >= task_.hold_time + 0.5
        return monitor.failed or (status.finished and (monitor.success or settled))

    if meshcat is not None:
        meshcat.StartRecording()
    watch(0.0)
    run = run_episode(simulator, time_limit or task_.time_limit, watch, step=0.05)
    result = {
        "task": task_.name,
        "instruction": task,
        "seed": seed,
        "split": split,
        "affordance": affordance,
        "success": bool(monitor.success),
        "monitor": monitor.summary(),
        "episode": episode.to_dict(),
        "sequencer": {"phase": run.phase, "reason": run.reason, "phases": run.phases},
        "sim_time_s": run.sim_time,
        "wall_time_s": run.wall_time,
        "max_abs_torque_nm": run.max_abs_torque,
        "max_torque_rate_nm_s": run.max_torque_rate,
        "outputs": {},
    }
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        save_scenario(scenario, out_dir / "scenario.yaml")
        result["outputs"]["scenario"] = str(out_dir / "scenario.yaml")
        if meshcat is not None:
            meshcat.StopRecording()
            meshcat.PublishRecording()
            (out_dir / "recording.html").write_text(meshcat.StaticHtml())
            result["outputs"]["meshcat recording"] = str(out_dir / "recording.html")
        result["outputs"]["result"] = str(out_dir / "result.json")
        (out_dir / "result.json").write_text(json.dumps(result, indent=2, default=_plain))
    return json.loads(json.dumps(result, default=_plain))


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
