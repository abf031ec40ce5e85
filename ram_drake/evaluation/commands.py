"""`ram-drake simulate`: the default scenario, or one task-suite episode with an affordance source."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ram_drake import arguments
from ram_drake.perception.commands import add_demo_arguments
from ram_drake.station.commands import add_scenario_arguments

if TYPE_CHECKING:  # the episode module imports Drake: only when an episode runs
    from ram_drake.evaluation.episode import TaskEpisodeResult

TASK_DIR_HELP = "user task directory (default: $RAM_DRAKE_TASKS or ~/.config/ram_drake/tasks)"


def register(subparsers: argparse._SubParsersAction) -> None:
    simulate = subparsers.add_parser(
        "simulate",
        help="simulate a scenario (or a task episode) and write its result and a Meshcat recording",
        description="Without --task: the scenario's robot holding its pose. With --task: one episode of "
        "the task suite, the robot executing the chosen affordance source's affordance.",
    )
    add_scenario_arguments(simulate)
    simulate.add_argument("--task", help='a task name ("open the drawer") or a free instruction')
    simulate.add_argument("--task-dir", type=Path, help=TASK_DIR_HELP)
    simulate.add_argument(
        "--seed", type=arguments.seed, default=0, help="episode seed (object, pose, initial state)"
    )
    simulate.add_argument(
        "--split",
        default="evaluation",
        choices=("evaluation", "memory"),
        help="which object instances to draw from",
    )
    simulate.add_argument(
        "--affordance",
        choices=("oracle", "ram"),
        help="affordance source: ram (RAM's perception, needs --memory) or oracle (simulation-only "
        "ground truth, an upper bound; the default without --demo)",
    )
    simulate.add_argument(
        "--memory", type=Path, help="affordance memory directory (for --affordance ram, or --demo RECORD_ID)"
    )
    simulate.add_argument(
        "--backend", default="default", help="feature backend for --affordance ram or --demo"
    )
    add_demo_arguments(simulate)
    simulate.add_argument(
        "--out", type=arguments.output_directory, default=Path("out/simulate"), help="output directory"
    )
    simulate.add_argument(
        "--duration",
        type=arguments.positive_float,
        help="simulated seconds (default: scenario or task limit)",
    )
    simulate.add_argument("--no-meshcat", action="store_true", help="skip Meshcat (no server, no recording)")
    simulate.add_argument("--json", action="store_true", help="print the result as one JSON object")
    simulate.set_defaults(handler=run_simulate)

    collect = subparsers.add_parser(
        "collect",
        help="automatic data collection: the scripted expert (or RAM) performs tasks; successful "
        "recordings become memory records and/or robot episodes",
    )
    collect.add_argument(
        "memory",
        type=Path,
        nargs="?",
        help="memory store directory for the records (created if absent; optional with --affordance ram "
        "and --keep-episodes)",
    )
    collect.add_argument(
        "--affordance",
        default="oracle",
        choices=("oracle", "ram"),
        help="who acts: oracle (the scripted expert, privileged object knowledge) or ram (RAM's own "
        "perception over --perception-memory)",
    )
    collect.add_argument(
        "--perception-memory", type=Path, metavar="SRC", help="the memory RAM perceives with (for ram)"
    )
    collect.add_argument("--backend", default="default", help="feature backend for --affordance ram")
    collect.add_argument(
        "--task",
        action="append",
        dest="tasks",
        help="task name or instruction (repeat for several; default: the suite's 13 tasks)",
    )
    collect.add_argument("--task-dir", type=Path, help=TASK_DIR_HELP)
    collect.add_argument("--episodes", type=int, default=5, help="expert episodes per task")
    collect.add_argument(
        "--split",
        default="memory",
        choices=("memory", "evaluation"),
        help="object instances to use (memory: never seen in evaluation)",
    )
    collect.add_argument("--first-seed", type=arguments.seed, default=0)
    collect.add_argument(
        "--keep-episodes",
        type=arguments.output_directory,
        help="also save each successful recording as a robot-episode .npz here",
    )
    collect.add_argument(
        "--record-period",
        type=arguments.positive_float,
        default=0.2,
        help="simulated seconds between recorded samples",
    )
    collect.add_argument(
        "--workers",
        type=int,
        help="episodes run at once, in worker processes (default: the cores available; the memory is "
        "the same for any count)",
    )
    collect.set_defaults(handler=run_collect)

    export = subparsers.add_parser("export", help="write recorded episodes in another tool's format")
    formats = export.add_subparsers(dest="export_format", metavar="FORMAT", required=True)
    lerobot = formats.add_parser(
        "lerobot",
        help="robot episodes (.npz) as a LeRobot dataset (format v3.0): frames, joint state, actions, task",
    )
    lerobot.add_argument(
        "episodes", type=Path, nargs="+", metavar="EPISODES", help="episode .npz files or directories of them"
    )
    lerobot.add_argument("out", type=Path, metavar="OUT", help="the dataset directory to create")
    lerobot.add_argument(
        "--action",
        default="joint_position",
        choices=("joint_position", "torque"),
        help="action: the next step's joint positions (default) or the commanded joint torques; "
        "plus the gripper command",
    )
    lerobot.add_argument("--camera", default="camera0", help="camera name in the feature key")
    lerobot.add_argument("--robot-type", default="franka_panda", help="info.json's robot_type")
    lerobot.set_defaults(handler=run_export_lerobot)

    benchmark = subparsers.add_parser(
        "benchmark",
        help="success rates per task and method over evaluation episodes (resumable): the paper's "
        "Table 1, its ablations (Table 3, Fig. 6), and comparisons of result directories",
        description="Runs every method on the same episodes and writes OUT/episodes.jsonl, "
        "OUT/summary.json, OUT/table.md and OUT/success.png (with --ablation also OUT/ablation.md "
        "and OUT/data_amount.png). --compare A B prints per-task differences of two result "
        "directories; --table DIR... --out OUT rebuilds the tables from result directories.",
    )
    benchmark.add_argument("--task", action="append", dest="tasks", help="a task (repeat; default: all 13)")
    benchmark.add_argument("--seeds", type=int, default=3, help="episodes per task (seeds FIRST..FIRST+N-1)")
    benchmark.add_argument("--first-seed", type=arguments.seed, default=0, help="the first episode seed")
    benchmark.add_argument(
        "--split",
        default="evaluation",
        choices=("evaluation", "memory"),
        help="object instances: evaluation (reported figures) or memory (tuning on unseen memory seeds 5-9)",
    )
    benchmark.add_argument(
        "--affordance",
        metavar="METHOD[,METHOD...]",
        help="methods, comma-separated: ram, roboabc (Robo-ABC-style baseline), random (random contact "
        "and direction), oracle (ground truth); default oracle. ram and roboabc need --memory",
    )
    benchmark.add_argument(
        "--ablation",
        metavar="all|NAME[,NAME...]",
        help="RAM's ablations (default tasks: open the drawer, cabinet, microwave): no-task-retrieval, "
        "no-semantic-filter, no-geometric-retrieval, cross-task, backend-NAME, memory-FRACTION; all: "
        "every one (backends whose weights are missing are skipped), with ablation.md and data_amount.png",
    )
    benchmark.add_argument(
        "--memory-fraction",
        type=float,
        default=1.0,
        metavar="F",
        help="keep this share of each task's memory records (a fixed subset; 0 < F <= 1)",
    )
    benchmark.add_argument("--memory", type=Path, help="affordance memory directory (for ram, roboabc)")
    benchmark.add_argument("--backend", default="default", help="feature backend for ram and roboabc")
    benchmark.add_argument(
        "--out", type=arguments.output_directory, help="output directory (resumes if present)"
    )
    benchmark.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    benchmark.add_argument(
        "--workers", type=int, help="episodes run at once, in worker processes (default: the cores available)"
    )
    benchmark.add_argument(
        "--executor",
        default="process",
        choices=("process", "ray"),
        help="worker processes here, or Ray tasks",
    )
    benchmark.add_argument("--ray-address", help="a Ray cluster to run on (default: a local Ray instance)")
    benchmark.add_argument(
        "--compare",
        nargs=2,
        type=Path,
        metavar=("DIR_A", "DIR_B"),
        help="print B's success minus A's per task",
    )
    benchmark.add_argument(
        "--table",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="rebuild the tables of these result directories in --out",
    )
    benchmark.set_defaults(handler=run_benchmark_command)


def run_simulate(args: argparse.Namespace) -> None:
    from ram_drake.station.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    if args.task is None:
        from ram_drake.cli import CommandError
        from ram_drake.station.simulate import simulate_station

        if args.task_dir is not None:
            raise CommandError("--task-dir is for --task (the directory a user task is read from)")
        result = simulate_station(
            scenario, out_dir=args.out, duration=args.duration, record_meshcat=not args.no_meshcat
        ).to_dict()
        summary = [
            f"simulated {result['duration_s']:.2f} s in {result['wall_s']:.2f} s wall time",
            f"TCP drift: {1000 * result['tcp_drift_m']:.3f} mm",
        ]
    else:
        from ram_drake.evaluation.episode import find_task

        find_task(args.task, args.task_dir)  # an unknown task fails now, before perception loads
        result = simulate_task_episode(args, scenario).to_dict()  # the command's output is JSON
        monitor = result["monitor"]
        summary = [
            f"{result['task']} (seed {result['seed']}, {result['split']} instance, {result['affordance']} "
            f"affordance): {'SUCCESS' if result['success'] else 'failure'}",
            f"DoF of interest: {monitor['dof_value']:.3f} {monitor['dof_unit']} "
            f"(needs {monitor['criterion']})",
            f"sequencer: {result['sequencer']['phase']} {result['sequencer']['reason']}".rstrip(),
            f"simulated {result['sim_time_s']:.2f} s in {result['wall_time_s']:.2f} s wall time "
            f"({result['real_time_factor']:.2f}x real time)",
        ]
    if args.json:
        print(json.dumps(result))
        return
    print("\n".join(summary))
    for name, path in result["outputs"].items():
        print(f"{name}: {path}")


def simulate_task_episode(args: argparse.Namespace, scenario) -> TaskEpisodeResult:
    """`simulate --task`: one episode with the oracle, RAM over --memory, or one-shot imitation of --demo."""
    import tempfile

    from ram_drake.cli import CommandError
    from ram_drake.evaluation.episode import run_task_episode
    from ram_drake.perception.commands import demo_store, uses_demo

    def run(affordance: str, perception) -> TaskEpisodeResult:
        return run_task_episode(
            args.task,
            seed=args.seed,
            split=args.split,
            affordance=affordance,
            scenario=scenario,
            out_dir=args.out,
            record_meshcat=not args.no_meshcat,
            time_limit=args.duration,
            perception=perception,
            task_dir=args.task_dir,
        )

    if not uses_demo(args):
        affordance = args.affordance or "oracle"
        return run(affordance, load_perception(args.memory, args.backend) if affordance == "ram" else None)
    if args.affordance is not None:
        raise CommandError("--demo is its own affordance source (one-shot imitation): drop --affordance")
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.oneshot import OneShotPerception
    from ram_drake.progress import feature_caching

    with tempfile.TemporaryDirectory(prefix="ram-drake-demo-") as scratch:
        store, record_id = demo_store(args, args.task, scratch)
        perception = OneShotPerception(store, record_id, make_backend(args.backend), progress=feature_caching)
        return run("oneshot", perception)


def perception_spec(memory: Path | None, backend: str):
    """The memory and backend RAM's perception is built from (checked here, before any episode runs)."""
    from ram_drake.cli import CommandError
    from ram_drake.evaluation.executors import PerceptionSpec
    from ram_drake.memory.store import MemoryStore

    if memory is None:
        raise CommandError(
            "--affordance ram (and roboabc, --ablation) needs --memory DIR "
            "(build one with `ram-drake collect`)"
        )
    MemoryStore.open(memory)  # a missing or corrupt memory fails now, with the store's message
    return PerceptionSpec(str(memory.resolve()), backend)


def load_perception(memory: Path | None, backend: str):
    """RAM's perception over a memory store (feature caches filled on first use, with progress)."""

    def progress(done: int, total: int) -> None:
        print(f"\rmemory features: {done}/{total}", end="\n" if done == total else "", file=sys.stderr)

    return perception_spec(memory, backend).build(progress)


def run_collect(args: argparse.Namespace) -> int:
    from ram_drake.cli import CommandError
    from ram_drake.evaluation.collect import collect_demonstrations, collection_tasks
    from ram_drake.evaluation.executors import available_cores
    from ram_drake.memory.store import MemoryStore
    from ram_drake.tasks.registry import TASKS

    if args.episodes < 1:
        raise CommandError(f"--episodes must be at least 1, got {args.episodes}")
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers must be at least 1, got {args.workers}")
    workers = available_cores() if args.workers is None else args.workers
    if args.affordance == "ram":
        if args.perception_memory is None:
            raise CommandError("--affordance ram needs --perception-memory SRC, the memory it perceives with")
        if args.memory is None and args.keep_episodes is None:
            raise CommandError("give MEMORY or --keep-episodes DIR (or both): otherwise nothing is kept")
    elif args.memory is None:
        raise CommandError("collecting with the expert needs MEMORY, the store the records go to")
    elif args.perception_memory is not None:
        raise CommandError("--perception-memory is for --affordance ram")
    # Every task resolves and has objects in the split before any model loads or store is created.
    tasks = [task.name for task in collection_tasks(args.tasks or list(TASKS), args.split, args.task_dir)]
    if args.memory is not None and Path(args.memory).exists() and not Path(args.memory).is_dir():
        raise CommandError(f"MEMORY {args.memory} is a file: give a memory directory (new or existing)")
    spec = perception = None
    if args.affordance == "ram":  # workers build theirs from spec; this one fills the feature caches once
        spec = perception_spec(args.perception_memory, args.backend)
        perception = load_perception(args.perception_memory, args.backend)
    store = None if args.memory is None else MemoryStore.open(args.memory, create=True)
    outcomes = collect_demonstrations(
        store,
        tasks,
        args.episodes,
        split=args.split,
        first_seed=args.first_seed,
        episodes_dir=args.keep_episodes,
        progress=print,
        affordance=args.affordance,
        perception=perception,
        record_period=args.record_period,
        workers=workers,
        perception_spec=spec,
        task_dir=args.task_dir,
    )
    print(collection_table(outcomes, store))
    kept = sum(outcome.episode_file is not None for outcome in outcomes)
    if args.keep_episodes is not None:
        print(f"{kept} of {len(outcomes)} episodes are kept in {args.keep_episodes}")
    if store is None:
        return 0 if kept else 1
    recorded = sum(outcome.record_id is not None for outcome in outcomes)
    print(
        f"{recorded} of {len(outcomes)} episodes are records in {args.memory} ({len(store)} records in all)"
    )
    for task in dict.fromkeys(outcome.task for outcome in outcomes):
        if not any(record.task == task for record in store.records()):
            print(
                f"warning: no record of {task!r} in {args.memory}: RAM will transfer from other tasks for it",
                file=sys.stderr,
            )
    return 0 if recorded else 1


def collection_table(outcomes, store) -> str:
    """Per task: episodes run and how many became records and the task's records in the store, or
    (without a store) how many were kept as robot episodes."""
    in_store: dict[str, int] = {}
    for record in [] if store is None else store.records():
        in_store[record.task] = in_store.get(record.task, 0) + 1
    rows: dict[str, list[int]] = {}
    for outcome in outcomes:
        row = rows.setdefault(outcome.task, [0, 0])
        row[0] += 1
        row[1] += (outcome.record_id if store is not None else outcome.episode_file) is not None
    width = max(len(task) for task in rows)
    if store is None:
        lines = [f"{'task':<{width}}  episodes  kept"]
        lines += [f"{task:<{width}}  {episodes:8d}  {kept:4d}" for task, (episodes, kept) in rows.items()]
        return "\n".join(lines)
    lines = [f"{'task':<{width}}  episodes  records  in memory"]
    for task, (episodes, records) in rows.items():
        lines.append(f"{task:<{width}}  {episodes:8d}  {records:7d}  {in_store.get(task, 0):9d}")
    return "\n".join(lines)


def run_export_lerobot(args: argparse.Namespace) -> None:
    from ram_drake.evaluation.export import export_lerobot

    dataset = export_lerobot(
        args.episodes,
        args.out,
        action=args.action,
        camera=args.camera,
        robot_type=args.robot_type,
        progress=print,
    )
    print(
        f"wrote {dataset.episodes} episodes, {dataset.frames} frames at {dataset.fps} fps, "
        f"{len(dataset.tasks)} tasks as a LeRobot v3.0 dataset in {dataset.root}"
    )


def run_benchmark_command(args: argparse.Namespace) -> None:
    from ram_drake.cli import CommandError
    from ram_drake.evaluation import benchmark as bench
    from ram_drake.evaluation import tables

    if args.compare is not None:
        try:
            rows = bench.compare_results(*args.compare)
        except bench.BenchmarkError as error:
            raise CommandError(str(error)) from None
        print(json.dumps(rows) if args.json else tables.comparison_text(rows, *map(str, args.compare)))
        return
    if args.out is None:
        raise CommandError("give --out DIR (or --compare DIR_A DIR_B)")
    if args.table is not None:
        try:
            rows = bench.combine_results(args.table)
        except bench.BenchmarkError as error:
            raise CommandError(str(error)) from None
        summary = bench.summarise_methods(rows)
        summary["tasks"] = list(dict.fromkeys(row["task"] for row in rows))
        summary["seeds"] = sorted({row["seed"] for row in rows})
        args.out.mkdir(parents=True, exist_ok=True)
        bench.write_outputs(args.out, summary, ablation=any(":" in name for name in summary["methods"]))
        _print_benchmark(args, summary)
        return
    if args.seeds < 1:
        raise CommandError(f"--seeds must be at least 1, got {args.seeds}")
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers must be at least 1, got {args.workers}")
    if not 0.0 < args.memory_fraction <= 1.0:
        raise CommandError(f"--memory-fraction must be in (0, 1], got {args.memory_fraction}")
    names = (args.affordance or ("ram" if args.ablation else "oracle")).split(",")
    if args.ablation and names != ["ram"]:
        raise CommandError("--ablation varies RAM: leave out --affordance (or give --affordance ram)")
    if args.ablation and args.memory_fraction < 1.0:
        raise CommandError("--ablation runs its own memory fractions (memory-F): leave out --memory-fraction")
    needs_memory = bool(args.ablation) or any(name in bench.PERCEIVED_METHODS for name in names)
    perception = perception_spec(args.memory, args.backend) if needs_memory else None
    tasks = args.tasks
    try:
        if args.ablation:
            variants = args.ablation.split(",")
            if variants == ["all"]:
                variants = bench.ablation_names(args.backend)
            methods = [bench.ablation_method(name, perception) for name in ["full", *variants]]
            tasks = tasks or list(bench.ABLATION_TASKS)
        else:
            methods = bench.methods_from_names(names, perception)
        methods = list(dict.fromkeys(bench.with_memory_fraction(m, args.memory_fraction) for m in methods))
    except bench.BenchmarkError as error:
        raise CommandError(str(error)) from None
    summary = bench.run_benchmark(
        args.out,
        tasks,
        args.seeds,
        methods,
        progress=lambda line: print(line, file=sys.stderr if args.json else sys.stdout, flush=True),
        split=args.split,
        first_seed=args.first_seed,
        workers=args.workers,
        executor=args.executor,
        ray_address=args.ray_address,
        progress_bar=sys.stderr.isatty(),
        ablation=bool(args.ablation),
    )
    _print_benchmark(args, summary)


def _print_benchmark(args: argparse.Namespace, summary: dict) -> None:
    from ram_drake.evaluation import tables

    if args.json:
        print(json.dumps(summary))
        return
    print(tables.results_markdown(summary))
    names = ["episodes.jsonl", "summary.json", "table.md", "success.png"]
    names += ["ablation.md", "data_amount.png"] if (args.out / "ablation.md").exists() else []
    for name in names:
        if (args.out / name).exists():
            print(f"{name}: {args.out / name}")
