"""`ram-drake tasks ...`: the simulation task suite.

    ram-drake tasks list [--json] [--task-dir DIR]
    ram-drake tasks show TASK_OR_INSTRUCTION [--seed N] [--split evaluation|memory] [--cache-dir DIR]
    ram-drake tasks export DIR [--category C]... [--split memory|evaluation|all]
    ram-drake tasks add SPEC.yaml [--task-dir DIR]

`show` resolves a free instruction ("please open the drawer to find utensils") to a task, draws
one episode and prints it as JSON (object instance, pose, DoF, handle, success criterion), writing
the generated model to the object cache. `export` writes the library's instances (SDF plus the
YAML object description) for inspection in other tools. `add` stores a user task (format:
ram_drake.tasks.user_tasks) in $RAM_DRAKE_TASKS or ~/.config/ram_drake/tasks.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ram_drake import arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    tasks = subparsers.add_parser("tasks", help="list, inspect and add simulation tasks")
    commands = tasks.add_subparsers(dest="tasks_command", metavar="SUBCOMMAND", required=True)

    listing = commands.add_parser("list", help="the 13 paper tasks and any user tasks")
    listing.add_argument("--json", action="store_true", help="print the suite as a JSON list")
    listing.add_argument(
        "--task-dir",
        type=Path,
        help="user task directory (default: $RAM_DRAKE_TASKS or ~/.config/ram_drake/tasks)",
    )
    listing.set_defaults(handler=list_tasks)

    show = commands.add_parser("show", help="resolve an instruction and print one episode as JSON")
    show.add_argument("task", help='a task name or a free instruction, e.g. "please open the drawer"')
    show.add_argument("--seed", type=arguments.seed, default=0, help="episode seed (default 0)")
    show.add_argument("--split", choices=["evaluation", "memory"], default="evaluation")
    show.add_argument("--cache-dir", type=Path, help="where generated models go (default ~/.cache/ram_drake)")
    show.add_argument("--task-dir", type=Path, help="user task directory")
    show.set_defaults(handler=show_task)

    export = commands.add_parser(
        "export", help="write the object instances' SDF and YAML files to a directory"
    )
    export.add_argument("out", type=Path, metavar="DIR")
    export.add_argument("--category", action="append", help="only these categories (repeatable; default all)")
    export.add_argument("--split", choices=["evaluation", "memory", "all"], default="all")
    export.set_defaults(handler=export_objects)

    add = commands.add_parser("add", help="validate a user task spec (YAML + SDF/URDF) and store it")
    add.add_argument("spec", type=Path, metavar="SPEC.yaml")
    add.add_argument("--task-dir", type=Path, help="user task directory")
    add.set_defaults(handler=add_task)


def list_tasks(args: argparse.Namespace) -> None:
    from ram_drake.tasks.registry import TASKS
    from ram_drake.tasks.user_tasks import available_tasks

    tasks = available_tasks(args.task_dir)
    rows = [dict(task.to_dict(), user=name not in TASKS) for name, task in tasks.items()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'task':24} {'kind':7} {'memory':>6} {'eval':>5}  success")
    for row in rows:
        hold = f" held {row['hold_time_s']:g} s" if row["hold_time_s"] else ""
        counts = f"{row['memory_instances']:6d} {row['evaluation_instances']:5d}"
        threshold = f"{row['success_threshold']:g} {row['threshold_unit']}{hold}"
        print(f"{row['name']:24} {row['kind']:7} {counts}  {threshold}{'  (user)' if row['user'] else ''}")


def show_task(args: argparse.Namespace) -> None:
    from ram_drake.tasks.user_tasks import find_task

    task = find_task(args.task, args.task_dir)
    episode = task.make_episode(args.seed, args.split, cache_dir=args.cache_dir)
    print(json.dumps(episode.to_dict(), indent=2))


def export_objects(args: argparse.Namespace) -> None:
    from ram_drake.tasks.objects.library import (
        CATEGORIES,
        ObjectLibraryError,
        generate_object,
        sample_parameters,
    )
    from ram_drake.tasks.registry import GeneratedObjects

    categories = args.category or list(CATEGORIES)
    unknown = sorted(set(categories) - set(CATEGORIES))
    if unknown:
        raise ObjectLibraryError(f"unknown categories {unknown}; the library has {list(CATEGORIES)}")
    splits = ["memory", "evaluation"] if args.split == "all" else [args.split]
    count = 0
    for category in categories:
        for split in splits:
            for seed in GeneratedObjects(category).instances(split):
                description = generate_object(category, sample_parameters(category, seed), args.out / split)
                print(f"{split:10} {category:12} seed {seed:4d}  {description.file.removeprefix('file://')}")
                count += 1
    print(f"wrote {count} objects (SDF + YAML description each) under {args.out}")


def add_task(args: argparse.Namespace) -> None:
    from ram_drake.tasks.user_tasks import add_user_task

    path = add_user_task(args.spec, args.task_dir)
    print(f"added user task from {args.spec} as {path}")
