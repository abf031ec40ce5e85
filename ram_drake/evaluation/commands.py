"""`ram-drake simulate`: the default scenario, or one task-suite episode with an affordance source."""

import argparse
import json
from pathlib import Path

from ram_drake.station.commands import add_scenario_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    simulate = subparsers.add_parser(
        "simulate",
        help="simulate a scenario (or a task episode) and write its result and a Meshcat recording",
        description="Without --task: the scenario's robot holding its pose. With --task: one episode of "
        "the task suite, the robot executing the chosen affordance source's affordance.",
    )
    add_scenario_arguments(simulate)
    simulate.add_argument("--task", help='a task name ("open the drawer") or a free instruction')
    simulate.add_argument("--seed", type=int, default=0, help="episode seed (object, pose, initial state)")
    simulate.add_argument(
        "--split",
        default="evaluation",
        choices=("evaluation", "memory"),
        help="which object instances to draw from",
    )
    simulate.add_argument(
        "--affordance",
        default="oracle",
        choices=("oracle", "ram"),
        help="affordance source: ram (RAM's perception, needs --memory) or oracle (simulation-only "
        "ground truth, an upper bound)",
    )
    simulate.add_argument("--memory", type=Path, help="affordance memory directory (for --affordance ram)")
    simulate.add_argument("--backend", default="default", help="feature backend for --affordance ram")
    simulate.add_argument("--out", type=Path, default=Path("out/simulate"), help="output directory")
    simulate.add_argument(
        "--duration", type=float, help="simulated seconds (default: scenario or task limit)"
    )
    simulate.add_argument("--no-meshcat", action="store_true", help="skip Meshcat (no server, no recording)")
    simulate.add_argument("--json", action="store_true", help="print the result as one JSON object")
    simulate.set_defaults(handler=run_simulate)

    collect = subparsers.add_parser(
        "collect",
        help="automatic data collection: a scripted expert performs tasks, recordings become memory records",
    )
    collect.add_argument("memory", type=Path, help="memory store directory (created if absent)")
    collect.add_argument(
        "--task",
        action="append",
        required=True,
        dest="tasks",
        help="task name or instruction (repeat for several)",
    )
    collect.add_argument("--episodes", type=int, default=3, help="episodes per task")
    collect.add_argument(
        "--split",
        default="memory",
        choices=("memory", "evaluation"),
        help="object instances to use (memory: never seen in evaluation)",
    )
    collect.add_argument("--first-seed", type=int, default=0)
    collect.add_argument(
        "--keep-episodes", type=Path, help="also save each recording as a robot-episode .npz here"
    )
    collect.set_defaults(handler=run_collect)

    benchmark = subparsers.add_parser(
        "benchmark", help="success rates per task over evaluation episodes (resumable), with a plot"
    )
    benchmark.add_argument("--task", action="append", dest="tasks", help="a task (repeat; default: all 13)")
    benchmark.add_argument("--seeds", type=int, default=3, help="episodes per task (seeds 0..N-1)")
    benchmark.add_argument("--affordance", default="oracle", choices=("oracle", "ram"))
    benchmark.add_argument("--memory", type=Path, help="affordance memory directory (for --affordance ram)")
    benchmark.add_argument("--backend", default="default", help="feature backend for --affordance ram")
    benchmark.add_argument("--out", type=Path, required=True, help="output directory (resumes if present)")
    benchmark.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    benchmark.set_defaults(handler=run_benchmark_command)


def run_simulate(args: argparse.Namespace) -> None:
    from ram_drake.station.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    if args.task is None:
        from ram_drake.station.simulate import simulate_station

        result = simulate_station(
            scenario, out_dir=args.out, duration=args.duration, record_meshcat=not args.no_meshcat
        )
        summary = [
            f"simulated {result['duration_s']:.2f} s in {result['wall_s']:.2f} s wall time",
            f"TCP drift: {1000 * result['tcp_drift_m']:.3f} mm",
        ]
    else:
        from ram_drake.evaluation.episode import run_task_episode

        result = run_task_episode(
            args.task,
            seed=args.seed,
            split=args.split,
            affordance=args.affordance,
            scenario=scenario,
            out_dir=args.out,
            record_meshcat=not args.no_meshcat,
            time_limit=args.duration,
            perception=load_perception(args.memory, args.backend) if args.affordance == "ram" else None,
        )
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


def load_perception(memory: Path | None, backend: str):
    """RAM's perception over a memory store (feature caches filled on first use, with progress)."""
    import sys

    from ram_drake.cli import CommandError

    if memory is None:
        raise CommandError("--affordance ram needs --memory DIR (build one with `ram-drake collect`)")
    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.pipeline import RamPerception

    def progress(done: int, total: int) -> None:
        print(f"\rmemory features: {done}/{total}", end="\n" if done == total else "", file=sys.stderr)

    return RamPerception(MemoryStore.open(memory), make_backend(backend), progress=progress)


def run_collect(args: argparse.Namespace) -> int:
    from ram_drake.evaluation.collect import collect_demonstrations
    from ram_drake.memory.store import MemoryStore

    store = MemoryStore.open(args.memory, create=True)
    outcomes = collect_demonstrations(
        store,
        args.tasks,
        args.episodes,
        split=args.split,
        first_seed=args.first_seed,
        episodes_dir=args.keep_episodes,
        progress=print,
    )
    recorded = sum(outcome.record_id is not None for outcome in outcomes)
    print(
        f"{recorded} of {len(outcomes)} episodes are records in {args.memory} ({len(store)} records in all)"
    )
    return 0 if recorded else 1


def run_benchmark_command(args: argparse.Namespace) -> None:
    import sys

    from ram_drake.evaluation.benchmark import format_table, run_benchmark

    if args.seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {args.seeds}")
    perception = load_perception(args.memory, args.backend) if args.affordance == "ram" else None
    summary = run_benchmark(
        args.out,
        args.tasks,
        args.seeds,
        args.affordance,
        perception,
        progress=lambda line: print(line, file=sys.stderr if args.json else sys.stdout, flush=True),
    )
    if args.json:
        print(json.dumps(summary))
        return
    print(format_table(summary))
    for name in ("episodes.jsonl", "summary.json", "success.png"):
        print(f"{name}: {args.out / name}")
