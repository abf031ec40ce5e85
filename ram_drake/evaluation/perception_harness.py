"""A perception-only harness for tuning RAM: no physics, only the first image of each episode.

For each (task, seed) it builds the episode's diagram, renders camera0 at the initial state, runs RAM
perception exactly as RamPerceptionSystem does (perception.pipeline.perceive_object_centric on the
target's label-image mask) and compares the result with the ground truth (evaluation.diagnostics).

    ram-drake diagnose perception --memory MEM --split memory --seeds 5-9 --out out/diagnose

Tune only on the memory split, on instances the memory was not built from (check_held_out warns
otherwise), never on evaluation seeds. Rendered scenes can be cached (scene_cache) so that trying
perception settings re-renders nothing.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ram_drake.evaluation.diagnostics import (
    CONTACT_TOLERANCE_M,
    CONTACT_TOLERANCE_PX,
    DIRECTION_TOLERANCE_DEG,
    PerceivedAffordance,
    SceneTruth,
    TargetPart,
    perception_diagnostics,
)
from ram_drake.geometry import CameraIntrinsics
from ram_drake.messages import contact_for_task_kind
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.pipeline import perceive_object_centric
from ram_drake.tasks.user_tasks import find_task

SCENE_FORMAT = 1  # version of the cached scene files


@dataclass(frozen=True)
class Scene:
    """An episode's initial view: camera0's images, the target's mask and the truth."""

    task: str
    seed: int
    split: str
    instance_seed: int
    mask: np.ndarray  # (H, W) bool, the target object's pixels (the simulator's label image)
    truth: SceneTruth  # with rgb and depth


def render_scene(task: str, seed: int, split: str, scenario=None) -> Scene:
    """Build the episode's diagram, put it in its initial state and render camera0."""
    from ram_drake.evaluation.diagnostics import capture_scene_truth
    from ram_drake.evaluation.episode import instance_labels, prepare_task_episode

    run = prepare_task_episode(task, seed, split, "oracle", scenario)
    truth = capture_scene_truth(run, render=True)
    label = np.asarray(run.station_output("camera0.label_image").data)[:, :, 0]
    mask = np.isin(label, instance_labels(run.plant, run.episode.target.model_instance))
    return Scene(run.task.name, seed, split, run.episode.instance_seed, mask, truth)


def save_scene(path: Path, scene: Scene) -> None:
    """One .npz per scene: images, mask, camera and the acceptable parts."""
    truth = scene.truth
    meta = {
        "format": SCENE_FORMAT,
        "task": scene.task,
        "seed": scene.seed,
        "split": scene.split,
        "instance_seed": scene.instance_seed,
        "category": truth.category,
        "kind": truth.kind,
        "intrinsics": asdict(truth.intrinsics),
        "parts": [
            {"name": p.name, "size": list(p.size), "motion": p.motion, "sign": p.sign} for p in truth.parts
        ],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".partial.npz")
    np.savez_compressed(
        partial,
        meta=np.array(json.dumps(meta)),
        rgb=truth.rgb,
        depth=truth.depth,
        mask=scene.mask,
        X_WC=truth.X_WC,
        X_WP=np.stack([p.X_WP for p in truth.parts]),
        axis_W=np.stack([p.axis_W for p in truth.parts]),
        origin_W=np.stack([p.origin_W for p in truth.parts]),
    )
    partial.replace(path)


def load_scene(path: Path) -> Scene | None:
    """A scene saved by save_scene, or None if the file is of another format."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != SCENE_FORMAT:
            return None
        parts = tuple(
            TargetPart(
                p["name"],
                data["X_WP"][i],
                tuple(p["size"]),
                p["motion"],
                data["axis_W"][i],
                data["origin_W"][i],
                p["sign"],
            )
            for i, p in enumerate(meta["parts"])
        )
        truth = SceneTruth(
            meta["task"],
            meta["category"],
            meta["kind"],
            parts,
            CameraIntrinsics(**meta["intrinsics"]),
            data["X_WC"],
            data["depth"],
            data["rgb"],
        )
        return Scene(meta["task"], meta["seed"], meta["split"], meta["instance_seed"], data["mask"], truth)


def scenes(
    tasks: Sequence[str],
    seeds: Sequence[int],
    split: str,
    scene_cache: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> Iterable[Scene]:
    """Render (or read from scene_cache) each task's scenes, task by task."""
    from ram_drake.evaluation.episode import find_task

    for task in tasks:
        name = find_task(task).name
        for seed in seeds:
            path = None
            if scene_cache is not None:
                path = Path(scene_cache) / f"{name.replace(' ', '_')}_{split}_{seed:03d}.npz"
                if path.exists() and (scene := load_scene(path)) is not None:
                    yield scene
                    continue
            if progress is not None:
                progress(f"rendering {name} seed {seed} ({split})")
            scene = render_scene(name, seed, split)
            if path is not None:
                save_scene(path, scene)
            yield scene


def check_held_out(store, scene_list: Sequence[Scene]) -> list[str]:
    """Warnings for scenes whose object instance one of the memory's records was collected on
    (records from `ram-drake collect` name their split and seed in their provenance)."""
    from ram_drake.evaluation.episode import find_task

    seen: set[tuple[str, str, int]] = set()
    for record in store.records():
        provenance = record.provenance
        if "split" in provenance and "seed" in provenance:
            try:
                instances = find_task(record.task).instances(provenance["split"])
            except ValueError:
                continue
            instance = instances[int(provenance["seed"]) % len(instances)]
            seen.add((record.task, provenance["split"], instance))
    return [
        f"{scene.task} seed {scene.seed} ({scene.split}) shows instance {scene.instance_seed}, which "
        "the memory holds a record of: it is not held out"
        for scene in scene_list
        if (scene.task, scene.split, scene.instance_seed) in seen
    ]


def diagnose_scene(perception, scene: Scene, instruction: str | None = None) -> dict[str, Any]:
    """One row: RAM perception on the scene (as RamPerceptionSystem runs it) against the truth."""
    truth = scene.truth
    row: dict[str, Any] = {
        "task": scene.task,
        "seed": scene.seed,
        "split": scene.split,
        "instance_seed": scene.instance_seed,
    }
    start = time.perf_counter()
    try:
        crop, result = perceive_object_centric(
            perception,
            truth.rgb,
            truth.depth,
            truth.intrinsics,
            instruction or scene.task,
            scene.mask,
            truth.X_WC,
            contact_for_task_kind(find_task(scene.task).kind),
        )
    except PerceptionError as error:
        row.update(
            {"error": f"{type(error).__name__}: {error}", "wall_ms": 1e3 * (time.perf_counter() - start)}
        )
        return row
    row["wall_ms"] = 1e3 * (time.perf_counter() - start)
    row["stage_ms"] = dict(result.stage_ms)
    diagnostics = perception_diagnostics(PerceivedAffordance.from_result(crop, result), truth)
    retrieval, transfer, lifting = diagnostics.retrieval, diagnostics.transfer, diagnostics.lifting
    row.update(
        {
            "record": retrieval.record,
            "record_task": retrieval.record_task,
            "retrieval_ok": retrieval.task_match and retrieval.object_match,
            "dtm_crop_px": transfer.dtm_crop_px,
            "dtm_image_px": transfer.dtm_image_px,
            "contact_on_part": transfer.contact_on_part,
            "direction_2d_error_deg": transfer.direction_2d_error_deg,
            "contact_to_part_m": lifting.contact_to_part_m,
            "direction_error_deg": lifting.direction_error_deg,
            "direction_right": lifting.direction_right,
        }
    )
    return row


def summarise_perception(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per task and over all tasks (the mean of the per-task figures): medians of DTM (crop px), 3D
    contact error (m), 2D and 3D direction errors (deg); rates (%) of right retrievals, contacts on
    the part, contacts within CONTACT_TOLERANCE_M in 3D and directions within the tolerance."""
    per_task: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        per_task.setdefault(row["task"], []).append(row)
    tasks = {task: _task_figures(task_rows) for task, task_rows in per_task.items()}
    keys = next(iter(tasks.values())).keys() if tasks else ()
    average = {}
    for key in keys:
        values = [figures[key] for figures in tasks.values() if figures[key] is not None]
        average[key] = float(np.mean(values)) if values else None
    return {"tasks": tasks, "average": average}


def _task_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def median(key: str) -> float | None:
        values = [row[key] for row in rows if row.get(key) is not None and math.isfinite(row[key])]
        return float(np.median(values)) if values else None

    def rate(test: Callable[[dict[str, Any]], bool]) -> float:
        # An episode whose perception raised counts as wrong.
        return 100.0 * sum(bool("error" not in row and test(row)) for row in rows) / len(rows)

    return {
        "episodes": len(rows),
        "errors": sum("error" in row for row in rows),
        "retrieval_ok_rate": rate(lambda row: row["retrieval_ok"]),
        "median_dtm_crop_px": median("dtm_crop_px"),
        "contact_on_part_rate": rate(lambda row: row["dtm_crop_px"] <= CONTACT_TOLERANCE_PX),
        "median_contact_to_part_m": median("contact_to_part_m"),
        "contact_3d_rate": rate(lambda row: row["contact_to_part_m"] <= CONTACT_TOLERANCE_M),
        "median_direction_2d_error_deg": median("direction_2d_error_deg"),
        "median_direction_error_deg": median("direction_error_deg"),
        "direction_right_rate": rate(lambda row: row["direction_error_deg"] <= DIRECTION_TOLERANCE_DEG),
        "median_wall_ms": median("wall_ms"),
    }


def format_perception_table(summary: dict[str, Any]) -> str:
    """The per-task figures as a text table (the average row is the mean over tasks)."""
    columns = [
        ("n", "episodes", "{:>3d}"),
        ("retr%", "retrieval_ok_rate", "{:>5.0f}"),
        ("DTMpx", "median_dtm_crop_px", "{:>5.1f}"),
        ("on%", "contact_on_part_rate", "{:>4.0f}"),
        ("3Dcm", "median_contact_to_part_m", "{:>5.1f}"),
        ("3D%", "contact_3d_rate", "{:>4.0f}"),
        ("d2D", "median_direction_2d_error_deg", "{:>4.0f}"),
        ("d3D", "median_direction_error_deg", "{:>4.0f}"),
        ("dir%", "direction_right_rate", "{:>4.0f}"),
        ("ms", "median_wall_ms", "{:>5.0f}"),
    ]
    rows = dict(summary["tasks"], average=summary["average"])
    width = max(len(task) for task in rows)
    lines = [f"{'task':<{width}}  " + "  ".join(title for title, _, _ in columns)]
    for task, figures in rows.items():
        cells = []
        for title, key, fmt in columns:
            value = figures.get(key)
            if value is None:
                cells.append("-".rjust(len(title)))
                continue
            if key == "median_contact_to_part_m":
                value = 100.0 * value
            if key == "episodes":
                value = int(round(value))
            cells.append(fmt.format(value).rjust(len(title)))
        lines.append(f"{task:<{width}}  " + "  ".join(cells))
    return "\n".join(lines)


def run_perception_check(
    perception,
    tasks: Sequence[str],
    seeds: Sequence[int],
    split: str = "memory",
    scene_cache: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Diagnose RAM perception on every (task, seed) scene: {"rows", "summary", "warnings"}."""
    scene_list = list(scenes(tasks, seeds, split, scene_cache, progress))
    warnings = check_held_out(perception.store, scene_list)
    rows = []
    for scene in scene_list:
        row = diagnose_scene(perception, scene)
        rows.append(row)
        if progress is not None:
            if "error" in row:
                progress(f"{scene.task} seed {scene.seed}: {row['error']}")
            else:
                progress(
                    f"{scene.task} seed {scene.seed}: DTM {row['dtm_crop_px']:.1f} px, "
                    f"3D {100 * row['contact_to_part_m']:.1f} cm, "
                    f"direction {row['direction_error_deg']:.0f} deg"
                )
    return {"rows": rows, "summary": summarise_perception(rows), "warnings": warnings}
