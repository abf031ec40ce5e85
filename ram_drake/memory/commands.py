"""`ram-drake memory ...`: inspect an affordance memory and add records from the three sources.

    ram-drake memory inspect DIR [--json] [--sheet OUT.png] [--limit N]
    ram-drake memory repair DIR
    ram-drake memory add-custom DIR --image IMG --task TEXT --object NAME --start U,V --end U,V [--mask M]
    ram-drake memory add-robot DIR EPISODE.npz... [--task TEXT] [--object NAME]
    ram-drake memory add-hoi DIR SEQUENCE.npz... [--object NAME]
    ram-drake memory serve DIR [--port P] [--host H] [--allow-remote]

The add commands create DIR if it does not exist. Pixels are (u, v): u to the right, v down.
"""

from __future__ import annotations

import argparse
import json
import signal
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the store and sources import numpy and PIL: keep `ram-drake --help` light
    from ram_drake.memory.sources.extraction import ExtractedRecord, IngestOutcome
    from ram_drake.memory.store import MemoryStore


def register(subparsers: argparse._SubParsersAction) -> None:
    memory = subparsers.add_parser("memory", help="inspect and build an affordance memory")
    commands = memory.add_subparsers(dest="memory_command", metavar="SUBCOMMAND", required=True)

    inspect = commands.add_parser(
        "inspect", help="counts per task and source; exit 1 if referenced files are missing"
    )
    inspect.add_argument("store", type=Path, metavar="DIR")
    inspect.add_argument("--json", action="store_true", help="print the summary as JSON")
    inspect.add_argument("--sheet", type=Path, metavar="OUT.png", help="write a contact sheet of the records")
    inspect.add_argument(
        "--limit", type=positive_int, default=48, help="records on the contact sheet (default 48)"
    )
    inspect.set_defaults(handler=inspect_store)

    repair = commands.add_parser(
        "repair", help="remove what an interrupted add left behind (orphan images, temporary files)"
    )
    repair.add_argument("store", type=Path, metavar="DIR")
    repair.set_defaults(handler=repair_store)

    custom = commands.add_parser("add-custom", help="add a two-click annotation of an image")
    custom.add_argument("store", type=Path, metavar="DIR")
    custom.add_argument("--image", type=Path, required=True, help="RGB image file")
    custom.add_argument("--task", required=True, help='task text, e.g. "open the drawer"')
    custom.add_argument("--object", required=True, dest="object_name", help='object name, e.g. "drawer"')
    custom.add_argument("--start", type=pixel, required=True, metavar="U,V", help="contact pixel")
    custom.add_argument("--end", type=pixel, required=True, metavar="U,V", help="pixel the motion goes to")
    custom.add_argument(
        "--mask", type=Path, help="object mask image (non-zero = object); default: whole image"
    )
    custom.add_argument("--waypoints", type=int, default=10, help="interpolated waypoints (default 10)")
    custom.set_defaults(handler=add_custom)

    robot = commands.add_parser("add-robot", help="extract records from robot episodes (.npz, DROID-like)")
    robot.add_argument("store", type=Path, metavar="DIR")
    robot.add_argument("episodes", type=Path, nargs="+", metavar="EPISODE")
    robot.add_argument("--task", help="task text for every record (default: the episode's task/instruction)")
    robot.add_argument("--object", dest="object_name", help="object name (default: from the task text)")
    robot.set_defaults(handler=add_robot)

    hoi = commands.add_parser("add-hoi", help="extract records from hand-object sequences (.npz, HOI4D-like)")
    hoi.add_argument("store", type=Path, metavar="DIR")
    hoi.add_argument("sequences", type=Path, nargs="+", metavar="SEQUENCE")
    hoi.add_argument("--object", dest="object_name", help="object name (default: from the task text)")
    hoi.set_defaults(handler=add_hoi)

    serve = commands.add_parser(
        "serve", help="a local page listing the records and annotating photos (two clicks) into DIR"
    )
    serve.add_argument("store", type=Path, metavar="DIR")
    serve.add_argument("--port", type=int, default=8770, help="TCP port (default 8770; 0: any free port)")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a non-loopback --host (whoever reaches the page can write to the memory)",
    )
    serve.set_defaults(handler=serve_page)


def pixel(text: str) -> tuple[float, float]:
    """Parse "U,V" into a (u, v) pixel."""
    try:
        u, v = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a pixel as U,V (e.g. 120,88), got {text!r}") from None
    return u, v


def positive_int(text: str) -> int:
    """Parse a count that must be at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def store_summary(store: MemoryStore) -> dict[str, Any]:
    """Counts per task, source and object, feature namespaces and missing files, as plain data."""
    records = store.records()
    tasks: dict[str, Counter] = {}
    for record in records:
        tasks.setdefault(record.task, Counter())[record.source] += 1
    return {
        "store": str(store.root),
        "records": len(records),
        "tasks": {
            task: {"total": sum(counts.values()), **dict(sorted(counts.items()))}
            for task, counts in sorted(tasks.items())
        },
        "sources": dict(sorted(Counter(r.source for r in records).items())),
        "objects": dict(sorted(Counter(r.object_name for r in records).items())),
        "feature_namespaces": store.feature_namespaces(),
        "missing_files": store.missing_files(),
        "orphan_files": store.orphan_files(),  # left by an interrupted add: `memory repair` removes them
    }


def inspect_store(args: argparse.Namespace) -> int:
    from ram_drake.memory.record import SOURCES
    from ram_drake.memory.store import MemoryStore

    store = MemoryStore.open(args.store, check_files=False)
    summary = store_summary(store)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"memory store {store.root}: {summary['records']} records, {len(summary['tasks'])} tasks")
        width = max([len(task) for task in summary["tasks"]] + [4])
        print(f"  {'task':<{width}}  {'total':>5}" + "".join(f"  {s:>6}" for s in SOURCES))
        for task, counts in summary["tasks"].items():
            print(
                f"  {task:<{width}}  {counts['total']:>5}"
                + "".join(f"  {counts.get(s, 0):>6}" for s in SOURCES)
            )
        if summary["feature_namespaces"]:
            print(f"feature caches: {', '.join(summary['feature_namespaces'])}")
        for missing in summary["missing_files"]:
            print(f"missing file: {missing}")
        for orphan in summary["orphan_files"]:
            print(f"orphan file: {orphan}")
        if summary["orphan_files"]:
            print(
                f"{len(summary['orphan_files'])} files no record uses (an add was interrupted); "
                f"`ram-drake memory repair {store.root}` removes them"
            )
    if args.sheet is not None:
        from ram_drake.memory.contact_sheet import draw_contact_sheet

        present = [r for r in store.records() if (store.root / r.image_path).is_file()]
        present = [r for r in present if (store.root / r.mask_path).is_file()][: args.limit]
        draw_contact_sheet(store, present).save(args.sheet)
        if not args.json:
            print(f"contact sheet of {len(present)} records written to {args.sheet}")
    return 1 if summary["missing_files"] else 0


def repair_store(args: argparse.Namespace) -> None:
    from ram_drake.memory.store import MemoryStore

    store = MemoryStore.open(args.store, check_files=False)
    removed = store.repair()
    for relative in removed:
        print(f"removed {relative}")
    print(f"removed {len(removed)} orphan files from {store.root} ({len(store)} records)")
    for missing in store.missing_files():
        print(f"missing file: {missing} (restore it: repair cannot)")


def add_custom(args: argparse.Namespace) -> None:
    from ram_drake.memory.sources.custom import (
        MAX_WAYPOINTS,
        extract_custom_record,
        load_mask_image,
        load_rgb_image,
    )
    from ram_drake.memory.sources.extraction import SourceDataError
    from ram_drake.memory.store import MemoryStore

    if not 2 <= args.waypoints <= MAX_WAYPOINTS:  # before the images are read
        raise SourceDataError(f"--waypoints must be 2 to {MAX_WAYPOINTS}, got {args.waypoints}")
    image = load_rgb_image(args.image)
    mask = None if args.mask is None else load_mask_image(args.mask)
    extracted = extract_custom_record(
        image,
        args.task,
        args.object_name,
        args.start,
        args.end,
        mask=mask,
        waypoint_count=args.waypoints,
        image_name=str(args.image),
    )
    record = extracted.append_to(MemoryStore.open(args.store, create=True))
    print(f"added {record.record_id} ({record.task!r}, {len(record.waypoints)} waypoints) to {args.store}")


def serve_page(args: argparse.Namespace) -> None:
    from ram_drake.memory.serve import make_server

    server = make_server(args.store, args.host, args.port, allow_remote=args.allow_remote)

    def stop(signum, frame):
        raise KeyboardInterrupt

    # Ctrl-C or SIGTERM stops it, also when it was started in the background of a script (the
    # shell starts those with SIGINT ignored, and Python keeps it so).
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(f"serving the memory {args.store} at {server.url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


def add_robot(args: argparse.Namespace) -> int:
    from ram_drake.memory.sources.robot import extract_robot_record, load_robot_episode

    def extract(path: Path) -> ExtractedRecord:
        episode = load_robot_episode(path)
        return extract_robot_record(
            episode, episode_name=path.stem, task=args.task, object_name=args.object_name
        )

    return _ingest(args.store, args.episodes, extract, "episodes")


def add_hoi(args: argparse.Namespace) -> int:
    from ram_drake.memory.sources.hoi import extract_hoi_record, load_hoi_sequence

    def extract(path: Path) -> ExtractedRecord:
        return extract_hoi_record(
            load_hoi_sequence(path), sequence_name=path.stem, object_name=args.object_name
        )

    return _ingest(args.store, args.sequences, extract, "sequences")


def _ingest(
    store_path: Path, paths: list[Path], extract: Callable[[Path], ExtractedRecord], what: str
) -> int:
    """Append what each file yields, print one line per file and a summary; an unreadable or unusable
    file is skipped with its reason and the rest go on. Exit status 1 if any file was not added."""
    from ram_drake.memory.sources.extraction import ingest_files
    from ram_drake.memory.store import MemoryStore

    def report(number: int, total: int, outcome: IngestOutcome) -> None:
        result = f"added {outcome.record_id}" if outcome.added else f"skipped: {outcome.reason}"
        print(f"[{number}/{total}] {outcome.name}: {result}", flush=True)

    outcomes = ingest_files(MemoryStore.open(store_path, create=True), paths, extract, on_outcome=report)
    added = sum(outcome.added for outcome in outcomes)
    skipped = f" ({len(outcomes) - added} skipped)" if added < len(outcomes) else ""
    print(f"added {added} of {len(outcomes)} {what} to {store_path}{skipped}")
    return 0 if added == len(outcomes) else 1
