"""Recorded robot episodes -> a LeRobot dataset, for policy learning (the paper's automatic data collection).

    ram-drake collect --affordance ram --perception-memory MEM --keep-episodes EPISODES ...
    ram-drake export lerobot EPISODES OUT

LeRobot itself does not install here (its releases for Python 3.11 pin torch < 2.11, ours is 2.14.1),
so this module writes LeRobot's documented on-disk format, codebase version v3.0 (what
`LeRobotDataset` of lerobot 0.4 reads), with pyarrow alone:

    OUT/meta/info.json                       fps, features, counts, path templates
    OUT/meta/tasks.parquet                   task text (the pandas index) -> task_index
    OUT/meta/episodes/chunk-000/file-000.parquet   one row per episode: episode_index, tasks, length,
                                             data/chunk_index, data/file_index, dataset_from_index,
                                             dataset_to_index, meta/episodes/*, stats/<feature>/<stat>
    OUT/meta/stats.json                      per feature min, max, mean, std, count (+ quantiles)
    OUT/data/chunk-CCC/file-FFF.parquet      the frames (here one file per episode)

Frame features (one row per recorded step):

    observation.images.<camera>  image (PNG bytes in the parquet, HF datasets' Image), H x W x 3
    observation.state            float32 [q_1..q_N (rad), hand_width (m)], measured
    observation.velocity         float32 [dq_1..dq_N] (rad/s), measured
    observation.ee_position      float32 [x, y, z] (m), the TCP in the world
    action                       float32 [a_1..a_N, gripper]: with action="joint_position" the joint
                                 positions of the next step (the last step repeats its own), with
                                 action="torque" the joint torques commanded at the step (Nm, gravity
                                 compensated by the robot); gripper is the commanded closedness in
                                 [0, 1] (0 open, 1 closed)
    timestamp, frame_index, episode_index, index, task_index   LeRobot's bookkeeping columns

Each episode's task text is its instruction. Episodes need the proprioception and commands of the
robot format (time, q, dq, tau_commanded, hand_width: sources/robot.py); recordings made before they
were logged are refused with the reason.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ram_drake.memory.sources.extraction import SourceDataError
from ram_drake.memory.sources.robot import RobotEpisode, load_robot_episode

CODEBASE_VERSION = "v3.0"
ACTIONS = ("joint_position", "torque")
CHUNKS_SIZE = 1000  # files per chunk directory (LeRobot's default)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot's stats keys q01, q10, q50, q90, q99
_REQUIRED = ("time", "q", "dq", "tau_commanded", "hand_width")


class ExportError(ValueError):
    """The episodes cannot become a LeRobot dataset as asked; the message says which and why."""


@dataclass(frozen=True)
class ExportedDataset:
    root: Path
    episodes: int
    frames: int
    fps: int
    tasks: list[str]
    features: dict[str, dict[str, Any]]


def episode_files(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The .npz episodes named: files as given, directories as their *.npz files in name order."""
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(path.glob("*.npz"))
            if not found:
                raise ExportError(f"{path} holds no .npz episodes")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise FileNotFoundError(f"episode {path} does not exist")
    return files


def export_lerobot(
    paths: Iterable[str | os.PathLike],
    out: str | os.PathLike,
    action: str = "joint_position",
    camera: str = "camera0",
    robot_type: str = "franka_panda",
    progress: Callable[[str], None] | None = None,
) -> ExportedDataset:
    """Write the robot episodes at `paths` (files or directories of .npz) as a LeRobot v3.0 dataset in
    the new directory `out` (written beside it and renamed into place: never half a dataset)."""
    if action not in ACTIONS:
        raise ExportError(f"action must be one of {list(ACTIONS)}, got {action!r}")
    out = Path(out)
    if out.exists():
        raise ExportError(f"{out} exists; export into a new directory")
    files = episode_files(paths)
    episodes = [_checked_episode(path) for path in files]
    fps = _common_fps(files, episodes)
    height, width = episodes[0].rgb.shape[1:3]
    joints = episodes[0].q.shape[1]
    for path, episode in zip(files, episodes, strict=True):
        if episode.rgb.shape[1:3] != (height, width) or episode.q.shape[1] != joints:
            raise ExportError(
                f"{path}: {episode.rgb.shape[2]}x{episode.rgb.shape[1]} frames and {episode.q.shape[1]} "
                f"joints, but {files[0].name} has {width}x{height} and {joints}: one dataset needs one shape"
            )
    features = _features(f"observation.images.{camera}", height, width, joints, action)
    tasks = list(dict.fromkeys(str(episode.instruction) for episode in episodes))

    staging = out.with_name(f".{out.name}.{uuid.uuid4().hex[:8]}.tmp")
    staging.mkdir(parents=True)
    try:
        rows, numeric_columns, image_stats, first_index = [], {}, [], 0
        for index, (path, episode) in enumerate(zip(files, episodes, strict=True)):
            columns = _frame_columns(episode, features, action)
            columns["episode_index"] = np.full(episode.steps, index, dtype=np.int64)
            columns["index"] = np.arange(first_index, first_index + episode.steps, dtype=np.int64)
            columns["task_index"] = np.full(episode.steps, tasks.index(str(episode.instruction)), np.int64)
            chunk, file = divmod(index, CHUNKS_SIZE)
            data_path = staging / DATA_PATH.format(chunk_index=chunk, file_index=file)
            _write_frames(data_path, columns, features)
            stats = _stats(columns, features)
            rows.append(
                {
                    "episode_index": index,
                    "tasks": [str(episode.instruction)],
                    "length": episode.steps,
                    "data/chunk_index": chunk,
                    "data/file_index": file,
                    "dataset_from_index": first_index,
                    "dataset_to_index": first_index + episode.steps,
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                    **{f"stats/{key}/{name}": value for key, s in stats.items() for name, value in s.items()},
                }
            )
            for key, values in columns.items():
                if features[key]["dtype"] != "image":
                    numeric_columns.setdefault(key, []).append(values)
            image_stats.append({k: v for k, v in stats.items() if features[k]["dtype"] == "image"})
            first_index += episode.steps
            if progress is not None:
                progress(f"[{index + 1}/{len(files)}] {path.name}: {episode.steps} frames")
        _write_episodes(staging / EPISODES_PATH.format(chunk_index=0, file_index=0), rows)
        _write_tasks(staging / TASKS_PATH, tasks)
        numeric = {key: np.concatenate(parts) for key, parts in numeric_columns.items()}
        stats = _stats(numeric, {key: ft for key, ft in features.items() if key in numeric})
        for key in image_stats[0]:
            stats[key] = _pooled_image_stats([episode_stats[key] for episode_stats in image_stats])
        _write_json(staging / "meta" / "stats.json", {key: stats[key] for key in features})
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": robot_type,
            "total_episodes": len(episodes),
            "total_frames": first_index,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": fps,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH,
            "video_path": None,
            "features": features,
        }
        _write_json(staging / "meta" / "info.json", info)
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return ExportedDataset(out, len(episodes), first_index, fps, tasks, features)


# --------------------------------------------------------------------------------------------------
# Episodes in


def _checked_episode(path: Path) -> RobotEpisode:
    try:
        episode = load_robot_episode(path)
    except SourceDataError as error:
        raise ExportError(str(error)) from None
    missing = [name for name in _REQUIRED if getattr(episode, name) is None]
    if missing:
        raise ExportError(
            f"{path} lacks {missing}: it was recorded before joint state and commands were logged; "
            f"record it again (ram-drake collect --keep-episodes DIR)"
        )
    if episode.steps < 2:
        raise ExportError(f"{path} has {episode.steps} step; an episode for policy learning needs 2 or more")
    return episode


def _common_fps(files: list[Path], episodes: list[RobotEpisode]) -> int:
    """The one integer frame rate of all episodes (LeRobot stores fps as an integer)."""
    rates = []
    for path, episode in zip(files, episodes, strict=True):
        steps = np.diff(np.asarray(episode.time, dtype=float))
        rate = 1.0 / float(np.median(steps))
        fps = round(rate)
        if fps < 1 or abs(rate - fps) > 1e-3 * fps or np.ptp(steps) > 1e-3 / fps:
            raise ExportError(
                f"{path}: samples every {np.median(steps):.4g} s (spread {np.ptp(steps):.2g} s); LeRobot "
                f"needs a steady integer frame rate (record with a --record-period of 1/n s)"
            )
        rates.append(fps)
    if len(set(rates)) > 1:
        raise ExportError(
            f"the episodes have different frame rates {sorted(set(rates))} fps; export them apart"
        )
    return rates[0]


def _features(image_key: str, height: int, width: int, joints: int, action: str) -> dict[str, dict]:
    joint_names = [f"joint_{i + 1}" for i in range(joints)]
    action_names = [
        f"{name}.{'position' if action == 'joint_position' else 'torque'}" for name in joint_names
    ]
    scalar = {"dtype": "int64", "shape": [1], "names": None}
    return {
        image_key: {"dtype": "image", "shape": [height, width, 3], "names": ["height", "width", "channels"]},
        "observation.state": {
            "dtype": "float32",
            "shape": [joints + 1],
            "names": [*joint_names, "hand_width"],
        },
        "observation.velocity": {"dtype": "float32", "shape": [joints], "names": joint_names},
        "observation.ee_position": {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]},
        "action": {"dtype": "float32", "shape": [joints + 1], "names": [*action_names, "gripper"]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": dict(scalar),
        "episode_index": dict(scalar),
        "index": dict(scalar),
        "task_index": dict(scalar),
    }


def _frame_columns(episode: RobotEpisode, features: dict[str, dict], action: str) -> dict[str, np.ndarray]:
    """The episode's per-frame columns (the bookkeeping ones but frame_index and timestamp excluded)."""
    image_key = next(key for key, ft in features.items() if ft["dtype"] == "image")
    fps = 1.0 / float(np.median(np.diff(episode.time)))
    q = np.asarray(episode.q, dtype=float)
    gripper = np.asarray(episode.gripper, dtype=float)[:, None]
    commanded = np.vstack([q[1:], q[-1:]]) if action == "joint_position" else episode.tau_commanded
    frame_index = np.arange(episode.steps, dtype=np.int64)
    return {
        image_key: np.asarray(episode.rgb),
        "observation.state": np.hstack([q, np.asarray(episode.hand_width)[:, None]]).astype(np.float32),
        "observation.velocity": np.asarray(episode.dq, dtype=np.float32),
        "observation.ee_position": np.asarray(episode.p_WE, dtype=np.float32),
        "action": np.hstack([commanded, gripper]).astype(np.float32),
        "timestamp": (frame_index / round(fps)).astype(np.float32),
        "frame_index": frame_index,
    }


# --------------------------------------------------------------------------------------------------
# Parquet and JSON out (the layout of LeRobot v3.0 as its writer leaves it)


def _hf_feature(feature: dict) -> dict:
    """The Hugging Face datasets feature (as stored in a parquet's "huggingface" metadata)."""
    if feature["dtype"] == "image":
        return {"_type": "Image"}
    value = {"dtype": feature["dtype"], "_type": "Value"}
    if feature["shape"] == [1]:
        return value
    return {"feature": value, "length": feature["shape"][0], "_type": "List"}


def _write_frames(path: Path, columns: dict[str, np.ndarray], features: dict[str, dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from PIL import Image

    arrays = {}
    for key, feature in features.items():
        values = columns[key]
        if feature["dtype"] == "image":
            image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
            encoded = []
            for number, frame in enumerate(values):
                buffer = io.BytesIO()
                Image.fromarray(frame).save(buffer, format="PNG")
                encoded.append({"bytes": buffer.getvalue(), "path": f"frame-{number:06d}.png"})
            arrays[key] = pa.array(encoded, type=image_type)
        elif feature["shape"] == [1]:
            arrays[key] = pa.array(values, type=pa.from_numpy_dtype(np.dtype(feature["dtype"])))
        else:
            flat = pa.array(values.reshape(-1), type=pa.from_numpy_dtype(np.dtype(feature["dtype"])))
            arrays[key] = pa.FixedSizeListArray.from_arrays(flat, feature["shape"][0])
    metadata = {"info": {"features": {key: _hf_feature(feature) for key, feature in features.items()}}}
    table = pa.table(arrays).replace_schema_metadata({"huggingface": json.dumps(metadata)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def _write_episodes(path: Path, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """tasks.parquet as pandas writes DataFrame({"task_index": ...}, index=tasks): LeRobot reads it with
    pandas.read_parquet and looks tasks up by the index."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_metadata = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table(
        {
            "task_index": pa.array(range(len(tasks)), pa.int64()),
            "__index_level_0__": pa.array(tasks, pa.string()),
        }
    ).replace_schema_metadata({"pandas": json.dumps(pandas_metadata)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _stats(columns: dict[str, np.ndarray], features: dict[str, dict]) -> dict[str, dict[str, Any]]:
    """LeRobot's per-feature statistics: images per channel in [0, 1] as (3, 1, 1), vectors per entry."""
    stats = {}
    for key, feature in features.items():
        values = columns[key]
        if feature["dtype"] == "image":
            stats[key] = _image_stats(values)
            continue
        vectors = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
        stats[key] = {
            "min": vectors.min(axis=0).tolist(),
            "max": vectors.max(axis=0).tolist(),
            "mean": vectors.mean(axis=0).tolist(),
            "std": vectors.std(axis=0).tolist(),
            "count": [len(values)],
            **{f"q{round(q * 100):02d}": np.quantile(vectors, q, axis=0).tolist() for q in QUANTILES},
        }
    return stats


def _image_stats(frames: np.ndarray) -> dict[str, Any]:
    """Per-channel min, max, mean and std of (T, H, W, 3) uint8 frames, in [0, 1], one frame at a time."""
    total, squares = np.zeros(3), np.zeros(3)
    for frame in frames:
        pixels = frame.reshape(-1, 3).astype(np.float64)
        total += pixels.sum(axis=0)
        squares += (pixels * pixels).sum(axis=0)
    count = frames.shape[0] * frames.shape[1] * frames.shape[2]
    mean = total / count
    std = np.sqrt(np.maximum(squares / count - mean * mean, 0.0))
    as_channels = lambda values: (np.asarray(values, dtype=float) / 255.0).reshape(3, 1, 1).tolist()  # noqa: E731
    return {
        "min": as_channels(frames.min(axis=(0, 1, 2))),
        "max": as_channels(frames.max(axis=(0, 1, 2))),
        "mean": as_channels(mean),
        "std": as_channels(std),
        "count": [len(frames)],
    }


def _pooled_image_stats(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """Image statistics of several episodes from theirs (exact: every frame has as many pixels)."""
    counts = np.array([part["count"][0] for part in parts], dtype=float)
    means = np.array([part["mean"] for part in parts])
    stds = np.array([part["std"] for part in parts])
    weights = (counts / counts.sum()).reshape(-1, 1, 1, 1)
    mean = (weights * means).sum(axis=0)
    variance = (weights * (stds**2 + (means - mean) ** 2)).sum(axis=0)
    return {
        "min": np.min([part["min"] for part in parts], axis=0).tolist(),
        "max": np.max([part["max"] for part in parts], axis=0).tolist(),
        "mean": mean.tolist(),
        "std": np.sqrt(variance).tolist(),
        "count": [int(counts.sum())],
    }


def _write_json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=4) + "\n")
