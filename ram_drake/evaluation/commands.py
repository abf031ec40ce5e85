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
        choices=("oracle",),
        help="affordance source: oracle (simulation-only ground truth, an upper bound)",
    )
    simulate.add_argument("--out", type=Path, default=Path("out/simulate"), help="output directory")
    simulate.add_argument(
        "--duration", type=float, help="simulated seconds (default: scenario or task limit)"
    )
    simulate.add_argument("--no-meshcat", action="store_true", help="skip Meshcat (no server, no recording)")
    simulate.add_argument("--json", action="store_true", help="print the result as one JSON object")
    simulate.set_defaults(handler=run_simulate)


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
        )
        monitor = result["monitor"]
        summary = [
            f"{result['task']} (seed {result['seed']}, {result['split']} instance, {result['affordance']} "
            f"affordance): {'SUCCESS' if result['success'] else 'failure'}",
            f"DoF of interest: {monitor['dof_value']:.3f} {monitor['dof_unit']} "
            f"(needs {monitor['criterion']})",
            f"sequencer: {result['sequencer']['phase']} {result['sequencer']['reason']}".rstrip(),
            f"simulated {result['sim_time_s']:.2f} s in {result['wall_time_s']:.2f} s wall time",
        ]
    if args.json:
        print(json.dumps(result))
        return
    print("\n".join(summary))
    for name, path in result["outputs"].items():
        print(f"{name}: {path}")
