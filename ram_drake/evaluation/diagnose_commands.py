"""`ram-drake diagnose perception`: RAM's perception against the simulator's truth, without physics."""

from __future__ import annotations

import argparse
from pathlib import Path

from ram_drake import arguments

STAGE_CONFIGS = ("retrieval", "transfer", "lifting")


def register(subparsers: argparse._SubParsersAction) -> None:
    diagnose = subparsers.add_parser("diagnose", help="stage diagnostics against the simulator's truth")
    areas = diagnose.add_subparsers(dest="diagnose_area", metavar="AREA", required=True)
    perception = areas.add_parser(
        "perception",
        help="RAM perception on each episode's first camera0 image, compared with the ground truth",
        description="For each task and seed: render camera0 at the episode's initial state, run RAM "
        "perception as the robot does (object-centric crop of the target's mask), and measure the "
        "retrieval (task and object match), the contact's distance to the target part (DTM, pixels of "
        "the 384 px crop; metres in 3D) and the direction's error against the part's true motion. "
        "Prints a per-task table and writes OUT/perception.json. Tune on the memory split, on seeds "
        "whose instances the memory does not hold (a warning names any that it does).",
    )
    perception.add_argument("--memory", type=Path, required=True, help="affordance memory directory")
    perception.add_argument("--task", action="append", dest="tasks", help="a task (repeat; default: all 13)")
    perception.add_argument(
        "--seeds", default="5-9", help="episode seeds: A-B (inclusive) or A,B,C (default 5-9)"
    )
    perception.add_argument("--split", default="memory", choices=("memory", "evaluation"))
    perception.add_argument("--backend", default="default", help="feature backend")
    for stage in STAGE_CONFIGS:
        perception.add_argument(
            f"--{stage}-option",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help=f"a field of perception.{stage}'s {stage.capitalize()}Config, repeatable",
        )
    perception.add_argument("--scene-cache", type=Path, help="keep rendered scenes here and reuse them")
    perception.add_argument(
        "--out", type=arguments.output_directory, default=Path("out/diagnose"), help="output directory"
    )
    perception.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    perception.set_defaults(handler=run_diagnose_perception)


def parse_seeds(text: str) -> list[int]:
    """ "5-9" -> [5, 6, 7, 8, 9]; "1,3" -> [1, 3]; ValueError naming the text otherwise."""
    try:
        if "-" in text:
            first, last = (int(part) for part in text.split("-"))
            seeds = list(range(first, last + 1))
        else:
            seeds = [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"--seeds must look like 5-9 or 1,3,4, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds must name at least one seed >= 0, got {text!r}")
    return seeds


def stage_config(stage: str, items: list[str]):
    """The stage's config (RetrievalConfig, TransferConfig or LiftingConfig) with KEY=VALUE fields set."""
    import dataclasses

    from ram_drake.fields import check_fields
    from ram_drake.perception.features import parse_backend_options
    from ram_drake.perception.lifting import LiftingConfig
    from ram_drake.perception.retrieval import RetrievalConfig
    from ram_drake.perception.transfer import TransferConfig

    config = {"retrieval": RetrievalConfig, "transfer": TransferConfig, "lifting": LiftingConfig}[stage]()
    options = parse_backend_options(items)
    fields = [field.name for field in dataclasses.fields(config)]
    check_fields(options, (), fields, f"--{stage}-option")
    return dataclasses.replace(config, **options)


def run_diagnose_perception(args: argparse.Namespace) -> None:
    import json
    import sys

    from ram_drake.evaluation.perception_harness import format_perception_table, run_perception_check
    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.features import make_backend
    from ram_drake.perception.pipeline import RamPerception
    from ram_drake.progress import feature_caching
    from ram_drake.tasks.registry import TASKS

    seeds = parse_seeds(args.seeds)
    configs = {stage: stage_config(stage, getattr(args, f"{stage}_option")) for stage in STAGE_CONFIGS}
    perception = RamPerception(
        MemoryStore.open(args.memory),
        make_backend(args.backend),
        progress=feature_caching,
        **configs,
    )
    log = sys.stderr if args.json else sys.stdout
    report = run_perception_check(
        perception,
        args.tasks or list(TASKS),
        seeds,
        args.split,
        args.scene_cache,
        progress=lambda line: print(line, file=log, flush=True),
    )
    for warning in report["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    report["settings"] = {
        "memory": str(args.memory),
        "split": args.split,
        "seeds": seeds,
        "backend": perception.backend.settings_key,
        **{stage: dataclasses_dict(config) for stage, config in configs.items()},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "perception.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.json:
        print(json.dumps(report["summary"]))
        return
    print(format_perception_table(report["summary"]))
    print(f"perception.json: {args.out / 'perception.json'}")


def dataclasses_dict(config) -> dict:
    import dataclasses

    return {key: _plain(value) for key, value in dataclasses.asdict(config).items()}


def _plain(value):
    if isinstance(value, tuple | list):
        return [_plain(item) for item in value]
    return value.item() if hasattr(value, "item") else value
