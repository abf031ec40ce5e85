"""`ram-drake export lerobot`: robot episodes -> LeRobot's v3.0 layout, read back with pyarrow alone
(the layout as LeRobot documents it, not this project's writer) to the same frames and actions."""

import io
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from ram_drake.cli import main
from ram_drake.evaluation.export import ExportError, export_lerobot
from ram_drake.memory.sources.robot import RobotEpisode, save_robot_episode

WIDTH, HEIGHT, JOINTS = 32, 24, 7


def make_episode(seed: int, steps: int, instruction: str, period: float = 0.2) -> RobotEpisode:
    rng = np.random.default_rng(seed)
    mask = np.zeros((HEIGHT, WIDTH), bool)
    mask[5:15, 8:20] = True
    return RobotEpisode(
        rgb=rng.integers(0, 256, (steps, HEIGHT, WIDTH, 3), dtype=np.uint8),
        K=np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]]),
        X_WC=np.eye(4),
        p_WE=rng.normal(size=(steps, 3)),
        gripper=np.linspace(0.0, 1.0, steps),
        object_mask=mask,
        instruction=instruction,
        time=np.arange(steps) * period,
        q=rng.normal(size=(steps, JOINTS)),
        dq=rng.normal(size=(steps, JOINTS)),
        tau_commanded=rng.normal(scale=5.0, size=(steps, JOINTS)),
        hand_width=np.linspace(0.08, 0.02, steps),
    )


@pytest.fixture
def episodes(tmp_path):
    directory = tmp_path / "episodes"
    directory.mkdir()
    episodes = [
        make_episode(1, 6, "open the drawer"),
        make_episode(2, 4, "pickup the mug"),
        make_episode(3, 5, "open the drawer"),
    ]
    for number, episode in enumerate(episodes):
        save_robot_episode(directory / f"episode_{number}.npz", episode)
    return directory, episodes


def read_back(root):
    """The dataset as a LeRobot reader sees it: info, tasks, episodes, and each episode's frame rows."""
    info = json.loads((root / "meta" / "info.json").read_text())
    tasks_table = pq.read_table(root / "meta" / "tasks.parquet").to_pylist()
    tasks = {row["__index_level_0__"]: row["task_index"] for row in tasks_table}
    rows = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    frames = []
    for row in rows:
        path = info["data_path"].format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        table = pq.read_table(root / path).to_pylist()
        frames.append([r for r in table if row["dataset_from_index"] <= r["index"] < row["dataset_to_index"]])
    return info, tasks, rows, frames


def test_three_episodes_read_back_with_the_same_frames_actions_and_tasks(episodes, tmp_path, capsys):
    directory, originals = episodes
    out = tmp_path / "dataset"
    assert main(["export", "lerobot", str(directory), str(out)]) == 0
    assert "wrote 3 episodes, 15 frames at 5 fps, 2 tasks" in capsys.readouterr().out
    info, tasks, rows, frames = read_back(out)
    assert info["codebase_version"] == "v3.0" and info["fps"] == 5 and info["robot_type"] == "franka_panda"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 15, 2)
    assert info["splits"] == {"train": "0:3"} and info["video_path"] is None
    features = info["features"]
    assert features["observation.images.camera0"] == {
        "dtype": "image",
        "shape": [HEIGHT, WIDTH, 3],
        "names": ["height", "width", "channels"],
    }
    assert features["observation.state"]["names"][-1] == "hand_width"
    assert features["action"]["names"] == [f"joint_{i}.position" for i in range(1, 8)] + ["gripper"]
    assert tasks == {"open the drawer": 0, "pickup the mug": 1}
    assert [row["tasks"] for row in rows] == [["open the drawer"], ["pickup the mug"], ["open the drawer"]]
    assert [(row["dataset_from_index"], row["dataset_to_index"]) for row in rows] == [
        (0, 6),
        (6, 10),
        (10, 15),
    ]

    for number, (episode, rows_of_episode) in enumerate(zip(originals, frames, strict=True)):
        assert len(rows_of_episode) == episode.steps
        for t, row in enumerate(rows_of_episode):
            image = np.asarray(Image.open(io.BytesIO(row["observation.images.camera0"]["bytes"])))
            assert np.array_equal(image, episode.rgb[t])  # PNG: lossless
            next_q = episode.q[min(t + 1, episode.steps - 1)]
            np.testing.assert_allclose(row["action"], [*next_q, episode.gripper[t]], rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(
                row["observation.state"], [*episode.q[t], episode.hand_width[t]], rtol=1e-6, atol=1e-6
            )
            np.testing.assert_allclose(row["observation.velocity"], episode.dq[t], rtol=1e-6, atol=1e-6)
            assert row["frame_index"] == t and row["episode_index"] == number
            assert row["timestamp"] == pytest.approx(t / 5, abs=1e-6)
            assert row["task_index"] == tasks[str(episode.instruction)]

    stats = json.loads((out / "meta" / "stats.json").read_text())
    all_q = np.concatenate([e.q for e in originals])
    np.testing.assert_allclose(stats["observation.state"]["mean"][:JOINTS], all_q.mean(axis=0), rtol=1e-6)
    all_pixels = np.concatenate([e.rgb for e in originals]).reshape(-1, 3) / 255.0
    np.testing.assert_allclose(np.ravel(stats["observation.images.camera0"]["std"]), all_pixels.std(axis=0))
    assert stats["action"]["count"] == [15] and len(stats["action"]["q50"]) == JOINTS + 1
    # Image columns carry the Hugging Face feature metadata, so `datasets` decodes them as images.
    schema = pq.read_schema(out / info["data_path"].format(chunk_index=0, file_index=0))
    hf = json.loads(schema.metadata[b"huggingface"])["info"]["features"]
    assert hf["observation.images.camera0"] == {"_type": "Image"}
    assert hf["action"] == {"feature": {"dtype": "float32", "_type": "Value"}, "length": 8, "_type": "List"}


def test_the_torque_action_is_the_commanded_torque(episodes, tmp_path):
    directory, originals = episodes
    dataset = export_lerobot([directory / "episode_1.npz"], tmp_path / "dataset", action="torque")
    assert dataset.features["action"]["names"][0] == "joint_1.torque"
    _, _, _, frames = read_back(tmp_path / "dataset")
    actions = np.array([row["action"] for row in frames[0]])
    np.testing.assert_allclose(actions[:, :JOINTS], originals[1].tau_commanded, rtol=1e-6, atol=1e-5)


def test_episodes_without_joint_state_uneven_rates_and_an_existing_out_are_refused(episodes, tmp_path):
    directory, originals = episodes
    old = RobotEpisode(**{**vars(originals[0]), "q": None, "dq": None, "tau_commanded": None})
    save_robot_episode(tmp_path / "old.npz", old)
    with pytest.raises(ExportError, match=r"old.npz lacks \['q', 'dq', 'tau_commanded'\]"):
        export_lerobot([tmp_path / "old.npz"], tmp_path / "a")
    save_robot_episode(tmp_path / "fast.npz", make_episode(4, 5, "open the drawer", period=0.1))
    with pytest.raises(ExportError, match=r"frame rates \[5, 10\] fps"):
        export_lerobot([directory / "episode_0.npz", tmp_path / "fast.npz"], tmp_path / "b")
    save_robot_episode(tmp_path / "odd.npz", make_episode(5, 5, "open the drawer", period=0.3))
    with pytest.raises(ExportError, match="steady integer frame rate"):
        export_lerobot([tmp_path / "odd.npz"], tmp_path / "c")
    (tmp_path / "taken").mkdir()
    with pytest.raises(ExportError, match="exists; export into a new directory"):
        export_lerobot([directory], tmp_path / "taken")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "episodes",
        "fast.npz",
        "odd.npz",
        "old.npz",
        "taken",
    ]
