"""`ram-drake transfer` and `ram-drake perf perception` (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ram_drake import arguments
from ram_drake.perception.features import BACKEND_NAMES

BACKEND_OPTION_HELP = (
    "a backend constructor option, repeatable: e.g. model_dir=DIR (dinov2, dift), weights_path=FILE "
    "(clip), bfloat16=true (default)"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    transfer = subparsers.add_parser(
        "transfer",
        help="retrieve a demonstration and transfer its affordance onto an RGB-D image",
        description="Run RAM perception on one image: retrieval from a memory store, 2D transfer, 3D "
        "lifting. Writes OUT/result.json and OUT/transfer.png.",
    )
    transfer.add_argument("--rgb", required=True, help="target colour image (PNG/JPEG)")
    transfer.add_argument("--depth", help="depth image: .npy float32 metres, or 16-bit PNG in millimetres")
    transfer.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (needed with --depth)")
    transfer.add_argument("--instruction", required=True, help='e.g. "open the drawer"')
    transfer.add_argument(
        "--memory",
        help="memory store directory (with --demo IMAGE ... there is none: the image is the memory)",
    )
    transfer.add_argument(
        "--mask",
        help="object mask PNG (nonzero = object); default: cut out of --depth by --segmenter (without "
        "--depth: the whole image)",
    )
    segmentation = transfer.add_argument_group(
        "segmentation without --mask (the object is named by one of these)"
    )
    segmentation.add_argument("--click", metavar="U,V", help="a pixel on the object (u right, v down)")
    segmentation.add_argument(
        "--box", metavar="U0,V0,U1,V1", help="a pixel box around the object (inclusive)"
    )
    segmentation.add_argument(
        "--segmenter",
        default="depth",
        help="depth (default: support plane and clusters, no weights) or open_vocabulary (a zero-shot "
        "detector finds the instruction's object; needs --segmenter-option model_dir=DIR)",
    )
    segmentation.add_argument(
        "--segmenter-option", action="append", default=[], metavar="KEY=VALUE", help="e.g. min_height_m=0.01"
    )
    transfer.add_argument("--backend", default="default", choices=BACKEND_NAMES)
    transfer.add_argument(
        "--backend-option", action="append", default=[], metavar="KEY=VALUE", help=BACKEND_OPTION_HELP
    )
    transfer.add_argument("--seed", type=arguments.seed, default=0, help="RANSAC and KMeans seed")
    ablations = transfer.add_argument_group("retrieval stages (the paper's ablations)")
    ablations.add_argument("--no-task-retrieval", action="store_true", help="search every task's records")
    ablations.add_argument("--no-semantic-filter", action="store_true")
    ablations.add_argument(
        "--no-geometric-retrieval", action="store_true", help="take the best semantic candidate"
    )
    ablations.add_argument(
        "--cross-task", action="store_true", help="never use the instruction's own task, only similar ones"
    )
    ablations.add_argument(
        "--silhouette-weight",
        type=arguments.non_negative_float,
        default=1.0,
        help="weight of the silhouette overlap beside IMD (0: IMD alone)",
    )
    add_demo_arguments(transfer)
    transfer.add_argument("--out", type=arguments.output_directory, required=True, help="output directory")
    transfer.set_defaults(handler=run_transfer)

    # `perf` is shared: another area may have created it (and its AREA subparsers) already.
    perf = subparsers.choices.get("perf") or subparsers.add_parser("perf", help="performance measurements")
    perf_areas = next(
        (action for action in perf._actions if isinstance(action, argparse._SubParsersAction)), None
    ) or perf.add_subparsers(dest="perf_area", metavar="AREA", required=True)
    perception = perf_areas.add_parser(
        "perception",
        help="per-stage perception timings on a synthetic memory",
        description="Build a synthetic memory (rendered-looking cabinets, drawers, microwaves) in a "
        "temporary directory, cache its features, time queries and print one JSON object.",
    )
    perception.add_argument("--records", type=int, default=660, help="memory size (default 660)")
    perception.add_argument("--backend", default="default", choices=BACKEND_NAMES)
    perception.add_argument(
        "--backend-option", action="append", default=[], metavar="KEY=VALUE", help=BACKEND_OPTION_HELP
    )
    perception.add_argument("--queries", type=int, default=5)
    perception.add_argument(
        "--threads", type=int, help="torch threads, set once before anything runs (default: torch's)"
    )
    perception.add_argument(
        "--cache-workers", type=int, default=1, help="processes caching the memory's features (default 1)"
    )
    perception.add_argument(
        "--memory-dir",
        type=Path,
        help="build the synthetic memory here and keep it for the next run (default: a temporary "
        "directory); above 660 records it also holds the scaled memory's global embeddings "
        "(5.1 GB for 1,000,000 records)",
    )
    perception.add_argument("--width", type=arguments.bounded_int(16), default=640)
    perception.add_argument("--height", type=arguments.bounded_int(16), default=480)
    perception.add_argument(
        "--view",
        choices=("object-centric", "full-frame"),
        default="object-centric",
        help="object-centric (default): perceive in the object's 384-pixel crop of the camera image, "
        "as the robot does, against records cut as `ram-drake collect` cuts them; full-frame: the "
        "whole width x height image against whole-image records",
    )
    perception.add_argument(
        "--check-exact",
        action="store_true",
        help="also perceive each query again (untimed) with exact IMD on every candidate's cached "
        "samples, and report how often the best record, the transferred record and the affordance "
        "are the same",
    )
    perception.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (default: a readable summary)",
    )
    perception.set_defaults(handler=run_perf_perception)


class TransferArgumentError(ValueError):
    """A `ram-drake transfer` argument is malformed."""


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    """One-shot imitation's arguments (`transfer` and `simulate`): --demo and its clicks."""
    demo = parser.add_argument_group(
        "one-shot imitation (retrieval skipped: the affordance is transferred from this demonstration)"
    )
    demo.add_argument(
        "--demo",
        metavar="RECORD_ID|IMAGE",
        help="a record id of --memory, or (with --demo-start and --demo-end) an image showing the task",
    )
    demo.add_argument(
        "--demo-start", metavar="U,V", help="the demonstration's contact pixel (u right, v down)"
    )
    demo.add_argument("--demo-end", metavar="U,V", help="the pixel the demonstrated motion goes to")
    demo.add_argument(
        "--demo-mask", metavar="M", help="the demonstrated object's mask PNG (nonzero = object)"
    )


def demo_store(args: argparse.Namespace, instruction: str, scratch: str):
    """The (store, record id) that --demo names: a record of args.memory, or an image made into a
    one-record memory in the empty directory `scratch`, which must outlive its use."""
    from ram_drake.perception.oneshot import demonstration_store

    start = parse_numbers(args.demo_start, 2, "--demo-start", "u,v")
    end = parse_numbers(args.demo_end, 2, "--demo-end", "u,v")
    if args.demo is None:
        raise TransferArgumentError("--demo-start, --demo-end and --demo-mask go with --demo IMAGE")
    return demonstration_store(instruction, args.demo, args.memory, start, end, args.demo_mask, scratch)


def uses_demo(args: argparse.Namespace) -> bool:
    """Whether the command line asks for one-shot imitation."""
    return any(value is not None for value in (args.demo, args.demo_start, args.demo_end, args.demo_mask))


def check_instruction(instruction: str, store) -> None:
    """Refuse an instruction retrieval could not parse (empty, no object), before any model loads;
    store: the memory retrieved from (its object names), None for --demo."""
    from ram_drake.perception.errors import PerceptionError
    from ram_drake.perception.retrieval import parse_instruction

    known_objects = [] if store is None else [record.object_name for record in store.records()]
    try:
        parse_instruction(instruction, known_objects)
    except PerceptionError as error:
        raise TransferArgumentError(f"--instruction: {error}") from None


def parse_intrinsics(text: str, width: int, height: int):
    from ram_drake.geometry import CameraIntrinsics

    try:
        fx, fy, cx, cy = (float(part) for part in text.split(","))
    except ValueError:
        raise TransferArgumentError(
            f"--intrinsics must be four comma-separated numbers fx,fy,cx,cy (pixels), got {text!r}"
        ) from None
    return CameraIntrinsics(width, height, fx, fy, cx, cy)


def read_rgb(path: str):
    """--rgb as (H, W, 3) uint8, decoded as memory images are (memory.sources.custom)."""
    from ram_drake.memory.sources.custom import load_rgb_image

    return _read_image(load_rgb_image, "--rgb", path)


def read_mask(path: str, shape: tuple[int, int]):
    """--mask as (H, W) bool, non-zero pixels the object: the rule add-custom and memory serve use."""
    from ram_drake.memory.sources.custom import load_mask_image

    mask = _read_image(load_mask_image, "--mask", path)
    if mask.shape != shape:
        raise TransferArgumentError(
            f"--mask is {mask.shape[1]}x{mask.shape[0]} but --rgb is {shape[1]}x{shape[0]}; they must match"
        )
    return mask


def _read_image(load, flag: str, path: str):
    from ram_drake.memory.sources.extraction import SourceDataError

    try:
        return load(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{flag} {path} does not exist") from None
    except SourceDataError as error:  # not an image, a directory, an empty mask
        raise TransferArgumentError(f"{flag}: {error}") from None


def parse_numbers(
    text: str | None, count: int, flag: str, form: str, size: tuple[int, int] | None = None
) -> tuple[float, ...] | None:
    """count finite comma-separated pixel coordinates (u, v pairs), inside an image of size
    (width, height) when given."""
    if text is None:
        return None
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise TransferArgumentError(
            f"{flag} must be {count} comma-separated pixel coordinates {form}, got {text!r}"
        )
    if size is not None:
        width, height = size
        pairs = zip(values[::2], values[1::2], strict=True)
        if any(not (0 <= u < width and 0 <= v < height) for u, v in pairs):
            raise TransferArgumentError(f"{flag} {text} lies outside the {width}x{height} image")
    return values


def segment_for_transfer(args: argparse.Namespace, rgb, depth, intrinsics, click, box):
    """The object's Segmentation by --segmenter, named by the --click point, the --box (parsed, or
    None) or the instruction's object."""
    from ram_drake.perception.features import parse_backend_options
    from ram_drake.perception.retrieval import parse_instruction
    from ram_drake.perception.segmentation import RgbdFrame, SegmentationPrompt, make_segmenter

    segmenter = make_segmenter(args.segmenter, **parse_backend_options(args.segmenter_option))
    prompt = SegmentationPrompt(
        point_uv=click,
        box_uv=box,
        object_name=parse_instruction(args.instruction).object_name,
    )
    return segmenter.segment(RgbdFrame(rgb, depth, intrinsics), prompt)


def save_mask(mask, path) -> None:
    import numpy as np
    from PIL import Image

    Image.fromarray(mask.astype(np.uint8) * 255).save(path)


def run_transfer(args: argparse.Namespace) -> None:
    import sys
    import tempfile
    from pathlib import Path

    from ram_drake.geometry import GeometryError, load_depth_image
    from ram_drake.memory.store import MemoryStore

    if args.memory is None and not uses_demo(args):
        raise TransferArgumentError(
            "give --memory DIR to retrieve from, or --demo to transfer from one demonstration"
        )
    store = None if uses_demo(args) else MemoryStore.open(args.memory)
    check_instruction(args.instruction, store)
    rgb = read_rgb(args.rgb)
    height, width = rgb.shape[:2]
    depth = intrinsics = None
    if args.depth:
        if not args.intrinsics:
            raise TransferArgumentError("--depth needs --intrinsics fx,fy,cx,cy to lift the affordance to 3D")
        try:
            depth = load_depth_image(args.depth)
        except (GeometryError, FileNotFoundError) as error:
            raise TransferArgumentError(f"--depth: {error}") from None
        if depth.shape != (height, width):
            raise TransferArgumentError(
                f"--depth is {depth.shape[1]}x{depth.shape[0]} but --rgb is {width}x{height}; they must match"
            )
    if args.intrinsics:
        intrinsics = parse_intrinsics(args.intrinsics, width, height)
    if args.intrinsics and depth is None:
        raise TransferArgumentError("--intrinsics is for lifting --depth: give --depth too, or drop it")
    if (args.click or args.box) and (args.mask or depth is None):
        raise TransferArgumentError("--click and --box name the object to segment: give --depth, not --mask")
    click = parse_numbers(args.click, 2, "--click", "u,v", (width, height))
    box = parse_numbers(args.box, 4, "--box", "u0,v0,u1,v1", (width, height))
    segmentation = None
    if args.mask:
        mask, segmenter = read_mask(args.mask, (height, width)), "mask_file"
    elif depth is not None:
        segmentation = segment_for_transfer(args, rgb, depth, intrinsics, click, box)
        mask, segmenter = segmentation.mask, segmentation.segmenter
    else:
        mask, segmenter = None, "whole_image"
        print(
            "ram-drake transfer: no --mask given: the whole image is treated as the object", file=sys.stderr
        )
    out = Path(args.out)
    with tempfile.TemporaryDirectory(prefix="ram-drake-demo-") as scratch:
        perception = transfer_perception(args, scratch, store)
        result = perception(rgb, depth, intrinsics, args.instruction, mask)
        write_transfer_outputs(args, out, perception, result, rgb, segmenter, segmentation)


def transfer_perception(args: argparse.Namespace, scratch: str, store):
    """RAM's perception over store (--memory, opened), or one-shot imitation's over --demo when store
    is None (scratch: see demo_store)."""
    from ram_drake.perception.features import make_backend, parse_backend_options
    from ram_drake.perception.oneshot import OneShotPerception
    from ram_drake.perception.pipeline import RamPerception
    from ram_drake.perception.retrieval import RetrievalConfig
    from ram_drake.progress import feature_caching

    retrieval_config = RetrievalConfig(
        use_task_retrieval=not args.no_task_retrieval,
        use_semantic_filter=not args.no_semantic_filter,
        use_geometric_retrieval=not args.no_geometric_retrieval,
        cross_task=args.cross_task,
        silhouette_weight=args.silhouette_weight,
    )
    if store is None:
        if retrieval_config != RetrievalConfig():
            raise TransferArgumentError("the retrieval flags do not apply to --demo: it skips retrieval")
        store, record_id = demo_store(args, args.instruction, scratch)
        backend = make_backend(args.backend, **parse_backend_options(args.backend_option))
        return OneShotPerception(store, record_id, backend, seed=args.seed, progress=feature_caching)
    return RamPerception(
        store,
        make_backend(args.backend, **parse_backend_options(args.backend_option)),
        retrieval=retrieval_config,
        seed=args.seed,
        progress=feature_caching,
    )


def write_transfer_outputs(args, out, perception, result, rgb, segmenter, segmentation) -> None:
    """OUT/result.json, transfer.png (and mask.png when a segmenter made the mask)."""
    import json

    import numpy as np

    from ram_drake.perception.visualization import transfer_figure

    out.mkdir(parents=True, exist_ok=True)
    retrieval, a2, a3, record = result.retrieval, result.affordance_2d, result.affordance_3d, result.record
    summary = {
        "instruction": args.instruction,
        "segmenter": segmenter,  # what made the object mask: mask_file, whole_image or a segmenter's name
        "task": retrieval.instruction.task,
        "object_name": retrieval.instruction.object_name,
        "retrieved_record": record.record_id,  # the record whose affordance was transferred
        "retrieved_task": record.task,
        "cross_task": retrieval.cross_task,
        "contact_2d": a2.contact_uv.tolist(),
        "direction_2d": a2.direction_uv.tolist(),
        "contact_3d": None if a3 is None else a3.contact_C.tolist(),
        "direction_3d": None if a3 is None else a3.direction_C.tolist(),
        "frame_3d": "camera (x right, y down, z forward; metres)",
        "pixels": "(u, v): u right, v down",
        "scores": {
            "matched_tasks": retrieval.matched_tasks,
            "semantic": {i: retrieval.semantic_scores[i] for i in retrieval.semantic_candidates},
            "geometric": [
                {"record": i, "imd": imd, "silhouette_iou": iou, "cost": cost}
                for i, imd, iou, cost in retrieval.geometric
            ],
            "transfer_inlier_ratio": a2.inlier_ratio,
            # None: a waypoint carried over as a displacement, not matched
            "transfer_similarity": [None if np.isnan(value) else float(value) for value in a2.similarity],
            "lifting_angles_rad": None if a3 is None else a3.angles.tolist(),
        },
        "stage_ms": {**result.stage_ms, **retrieval.stage_ms},
        "backend": perception.backend.settings_key,
    }
    if uses_demo(args):  # one-shot imitation: retrieval skipped, the record is the demonstration
        summary["demonstration"] = {**perception.demonstration_info(), "memory": args.memory}
    if segmentation is not None:
        summary["segmentation"] = segmentation.details
        save_mask(segmentation.mask, out / "mask.png")
    (out / "result.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    figure = transfer_figure(record, perception.store.load_image(record), rgb, a2)
    figure.save(out / "transfer.png")
    source = "transferred from the demonstration" if uses_demo(args) else "retrieved"
    print(
        f"{source} {record.record_id} ({record.task}); wrote {out / 'result.json'} and {out / 'transfer.png'}"
    )


def run_perf_perception(args: argparse.Namespace) -> None:
    import json

    from ram_drake.perception.perf import cpu_line, run_perception_perf
    from ram_drake.progress import stderr_progress

    if min(args.records, args.queries, args.cache_workers, args.threads or 1) < 1:
        raise ValueError("--records, --queries, --threads and --cache-workers must be at least 1")
    from ram_drake.perception.features import parse_backend_options

    options = parse_backend_options(args.backend_option)
    report = run_perception_perf(
        args.records,
        args.backend,
        args.queries,
        args.width,
        args.height,
        backend_options=options,
        threads=args.threads,
        cache_workers=args.cache_workers,
        memory_dir=args.memory_dir,
        view=args.view,
        progress=stderr_progress,
        check_exact=args.check_exact,
    )
    if args.json:
        print(json.dumps(report))
        return
    print(f"CPU: {cpu_line(report['cpu'])}")
    print(
        f"{report['records']} records, {args.width}x{args.height} camera images ({args.view}), backend "
        f"{report['backend_settings_key']}, {report['queries']} queries (median ms):"
    )
    for stage, ms in report["stage_ms"].items():
        print(f"  {stage:<20} {ms:8.1f}")
    print(f"  {'total':<20} {report['total_ms']:8.1f}")
    per_query = report["retrieval_ms_per_query"]
    print(
        f"  {'retrieval stages':<20} {report['retrieval_ms']:8.1f}"
        f"   (queries {min(per_query):.1f} to {max(per_query):.1f})"
    )
    print(
        f"model loads per query {report['model_loads_per_query']:g}, "
        f"feature extractions per query {report['feature_extractions_per_query']:g}, "
        f"peak resident memory {report['peak_resident_mb']:.0f} MB, "
        f"index build {report['setup_s']['index_build']:.1f} s"
    )
    if "exact_imd_agreement" in report:
        same = report["exact_imd_agreement"]
        print(
            f"the same as exact IMD in {same['queries']} queries: best record {same['best_record']}, "
            f"transferred record {same['transferred_record']}, affordance {same['affordance']}"
        )
