"""`ram-drake memory ...` run in-process through ram_drake.cli.main."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image

from ram_drake.cli import main
from ram_drake.memory import store as store_module
from ram_drake.memory.contact_sheet import CONTACT_COLOUR
from ram_drake.memory.sources.hoi import HoiSequence, save_hoi_sequence
from ram_drake.memory.sources.robot import RobotEpisode, save_robot_episode
from ram_drake.memory.store import MemoryStore

WIDTH, HEIGHT = 40, 30


def object_mask() -> np.ndarray:
    mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
    mask[8:24, 10:34] = True
    return mask


def write_image_and_mask(tmp_path):
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)).save(tmp_path / "photo.png")
    Image.fromarray(object_mask().astype(np.uint8) * 255).save(tmp_path / "mask.png")


def write_episode(path, gripper_closes: bool = True) -> None:
    """Camera at the world origin looking along +z (X_WC = I); the hand closes at step 4 at pixel
    (20, 15) and then moves +2 px in u per step at 1 m depth."""
    steps, f = 12, 50.0
    uv = np.array([[5.0, 5.0]] * 4 + [[20.0 + 2 * i, 15.0] for i in range(steps - 4)])
    p_WE = np.stack([(uv[:, 0] - 19.5) / f, (uv[:, 1] - 14.5) / f, np.ones(steps)], axis=1)
    episode = RobotEpisode(
        rgb=np.zeros((steps, HEIGHT, WIDTH, 3), np.uint8),
        K=np.array([[f, 0, 19.5], [0, f, 14.5], [0, 0, 1]]),
        X_WC=np.eye(4),
        p_WE=p_WE,
        gripper=(np.arange(steps) >= 4).astype(float) if gripper_closes else np.zeros(steps),
        object_mask=object_mask(),
        instruction="open the drawer",
    )
    save_robot_episode(path, episode)


def test_add_custom_then_inspect_json(tmp_path, capsys):
    write_image_and_mask(tmp_path)
    memory = tmp_path / "new-memory"
    status = main(
        ["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task",
         "open the drawer", "--object", "drawer", "--start", "12,10", "--end", "30,10",
         "--mask", str(tmp_path / "mask.png")]
    )  # fmt: skip
    assert status == 0
    assert "added 000000-" in capsys.readouterr().out
    record = MemoryStore.open(memory).records()[0]
    np.testing.assert_allclose(record.waypoints[[0, -1]], [[12, 10], [30, 10]])
    np.testing.assert_array_equal(MemoryStore.open(memory).load_mask(record), object_mask())

    assert main(["memory", "inspect", str(memory), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["records"] == 1
    assert summary["tasks"] == {"open the drawer": {"total": 1, "custom": 1}}
    assert summary["objects"] == {"drawer": 1}
    assert summary["missing_files"] == []


def test_inspect_sheet_writes_a_png_with_the_contact_drawn(tmp_path, capsys):
    write_image_and_mask(tmp_path)
    memory = tmp_path / "memory"
    for start in ("12,10", "25,20"):
        main(["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task",
              "open the drawer", "--object", "drawer", "--start", start, "--end", "30,12"])  # fmt: skip
    sheet = tmp_path / "sheet.png"
    assert main(["memory", "inspect", str(memory), "--sheet", str(sheet)]) == 0
    out = capsys.readouterr().out
    assert "2 records, 1 tasks" in out and "open the drawer" in out
    with Image.open(sheet) as image:
        pixels = np.asarray(image.convert("RGB"))
    assert pixels.shape == (240 * HEIGHT // WIDTH + 30, 2 * 240, 3)
    assert np.all(pixels == CONTACT_COLOUR, axis=2).any()


def test_add_custom_with_a_bad_click_fails_with_one_line(tmp_path, capsys):
    write_image_and_mask(tmp_path)
    status = main(
        ["memory", "add-custom", str(tmp_path / "memory"), "--image", str(tmp_path / "photo.png"), "--task",
         "open the drawer", "--object", "drawer", "--start", "2,2", "--end", "30,10", "--mask",
         str(tmp_path / "mask.png")]
    )  # fmt: skip
    assert status == 2
    err = capsys.readouterr().err
    assert "start pixel (2, 2) is not on the object mask" in err and err.count("\n") == 1


def test_add_robot_reports_each_episode_and_exits_nonzero_when_one_is_skipped(tmp_path, capsys):
    write_episode(tmp_path / "episode_0001.npz")
    write_episode(tmp_path / "episode_0002.npz", gripper_closes=False)
    memory = tmp_path / "memory"
    assert main(["memory", "add-robot", str(memory), str(tmp_path / "episode_0001.npz"),
                 str(tmp_path / "episode_0002.npz")]) == 1  # fmt: skip
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("[1/2] episode_0001: added 000000-")
    assert lines[1].startswith("[2/2] episode_0002: skipped: the gripper never closes")
    assert lines[2] == f"added 1 of 2 episodes to {memory} (1 skipped)"
    record = MemoryStore.open(memory).records()[0]
    np.testing.assert_allclose(record.waypoints[:3], [[20, 15], [22, 15], [24, 15]], atol=1e-9)
    assert record.object_name == "drawer"

    assert main(["memory", "add-robot", str(memory), str(tmp_path / "episode_0002.npz")]) == 1
    assert len(MemoryStore.open(memory)) == 1


def test_add_hoi_adds_a_sequence(tmp_path, capsys):
    keypoints = np.full((3, 21, 2), np.nan)
    keypoints[:, 0] = [[15, 12], [20, 12], [25, 12]]
    sequence = HoiSequence(
        rgb=np.zeros((3, HEIGHT, WIDTH, 3), np.uint8),
        hand_keypoints=keypoints,
        object_masks=np.repeat(object_mask()[None], 3, axis=0),
        segment=(0, 3),
        task="pick up the mug",
    )
    save_hoi_sequence(tmp_path / "mug.npz", sequence)
    assert main(["memory", "add-hoi", str(tmp_path / "memory"), str(tmp_path / "mug.npz")]) == 0
    assert "[1/1] mug: added 000000-" in capsys.readouterr().out
    assert MemoryStore.open(tmp_path / "memory").tasks() == ["pick up the mug"]


def test_inspect_reports_missing_dirs_and_files(tmp_path, capsys):
    assert main(["memory", "inspect", str(tmp_path / "nowhere")]) == 2
    assert "does not exist; create one" in capsys.readouterr().err
    write_image_and_mask(tmp_path)
    memory = tmp_path / "memory"
    main(["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task", "open it",
          "--object", "drawer", "--start", "1,1", "--end", "5,5"])  # fmt: skip
    record = MemoryStore.open(memory).records()[0]
    (memory / record.image_path).unlink()
    capsys.readouterr()
    assert main(["memory", "inspect", str(memory)]) == 1
    assert f"missing file: {record.record_id}: {record.image_path}" in capsys.readouterr().out


def test_add_custom_on_a_real_photo_with_a_binary_mask(tmp_path, real_rgbd_dir, capsys):
    """A real 1280x720 RealSense frame and its 1-bit workspace mask (GraspNet example data)."""
    scene = real_rgbd_dir / "graspnet-tabletop"
    memory = tmp_path / "memory"
    status = main(
        ["memory", "add-custom", str(memory), "--image", str(scene / "color.png"), "--task",
         "pick up the bottle", "--object", "bottle", "--start", "600,400", "--end", "600,300", "--mask",
         str(scene / "workspace_mask.png"), "--waypoints", "5"]
    )  # fmt: skip
    assert status == 0
    store = MemoryStore.open(memory)
    record = store.records()[0]
    assert record.image_size == (1280, 720)
    np.testing.assert_allclose(record.waypoints[:, 1], [400, 375, 350, 325, 300])
    with Image.open(scene / "color.png") as photo:
        np.testing.assert_array_equal(store.load_image(record), np.asarray(photo.convert("RGB")))
    with Image.open(scene / "workspace_mask.png") as mask:
        np.testing.assert_array_equal(store.load_mask(record), np.asarray(mask))
    # Outside the workspace mask (u < 242) the contact is refused.
    assert main(["memory", "add-custom", str(memory), "--image", str(scene / "color.png"), "--task", "t",
                 "--object", "o", "--start", "100,400", "--end", "600,300", "--mask",
                 str(scene / "workspace_mask.png")]) == 2  # fmt: skip
    assert "not on the object mask" in capsys.readouterr().err


def test_inspect_limit_must_be_positive(tmp_path, capsys):
    for limit in ("0", "-5", "many"):
        with pytest.raises(SystemExit) as exit:
            main(
                ["memory", "inspect", str(tmp_path), "--sheet", str(tmp_path / "sheet.png"), "--limit", limit]
            )
        assert exit.value.code == 2
        assert f"expected a positive integer, got '{limit}'" in capsys.readouterr().err
    assert not (tmp_path / "sheet.png").exists()


def test_add_robot_with_a_npy_file_skips_it_with_a_reason(tmp_path, capsys):
    with open(tmp_path / "episode.npy", "wb") as file:
        np.save(file, np.zeros(3))
    assert main(["memory", "add-robot", str(tmp_path / "memory"), str(tmp_path / "episode.npy")]) == 1
    out = capsys.readouterr().out
    assert "[1/1] episode: skipped: " in out and "is not a readable episode .npz" in out


@pytest.mark.parametrize("damage", ["truncated", "zeroed"])
def test_add_robot_skips_a_corrupt_npz_and_goes_on_with_the_rest(tmp_path, capsys, damage):
    write_episode(tmp_path / "good.npz")
    write_episode(tmp_path / "good2.npz")
    data = (tmp_path / "good.npz").read_bytes()
    if damage == "truncated":
        data = data[: len(data) // 2]
    else:  # the archive's directory intact, the compressed bytes of the first array overwritten
        data = data[:60] + bytes(200) + data[260:]
    (tmp_path / "bad.npz").write_bytes(data)
    memory = tmp_path / "memory"
    files = [str(tmp_path / name) for name in ("good.npz", "bad.npz", "good2.npz")]
    assert main(["memory", "add-robot", str(memory), *files]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith(f"[2/3] bad: skipped: {tmp_path / 'bad.npz'} is not a readable episode .npz")
    assert lines[2].startswith("[3/3] good2: added ")
    assert lines[3] == f"added 2 of 3 episodes to {memory} (1 skipped)"
    assert len(MemoryStore.open(memory)) == 2


def test_add_hoi_skips_a_corrupt_npz_and_goes_on_with_the_rest(tmp_path, capsys):
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not really a zip")
    keypoints = np.full((3, 21, 2), np.nan)
    keypoints[:, 0] = [[15, 12], [20, 12], [25, 12]]
    sequence = HoiSequence(
        rgb=np.zeros((3, HEIGHT, WIDTH, 3), np.uint8),
        hand_keypoints=keypoints,
        object_masks=np.repeat(object_mask()[None], 3, axis=0),
        segment=(0, 3),
        task="pick up the mug",
    )
    save_hoi_sequence(tmp_path / "mug.npz", sequence)
    memory = tmp_path / "memory"
    assert (
        main(["memory", "add-hoi", str(memory), str(tmp_path / "broken.npz"), str(tmp_path / "mug.npz")]) == 1
    )
    out = capsys.readouterr().out
    assert "[1/2] broken: skipped: " in out and "is not a readable sequence .npz" in out
    assert "[2/2] mug: added " in out and f"added 1 of 2 sequences to {memory} (1 skipped)" in out


def test_inspect_reports_and_repair_removes_what_a_killed_add_left(tmp_path, capsys, monkeypatch):
    write_image_and_mask(tmp_path)
    memory = tmp_path / "memory"
    add = ["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task", "open it",
           "--object", "drawer", "--start", "12,10", "--end", "30,10"]  # fmt: skip
    assert main(add) == 0
    # Killed after writing the image and the mask, before the record's line (store.py, step 2).
    with monkeypatch.context() as patch:
        patch.setattr(store_module, "_append_line", lambda path, line: 1 / 0)
        with pytest.raises(ZeroDivisionError):
            main(add)
    (memory / "images" / ".000002-0badf00d.png.1234abcd.tmp").write_bytes(b"half a png")
    features = memory / "features" / "default-0123"
    features.mkdir(parents=True)
    old, young = features / ".000000-aa.npz.00000000.tmp", features / ".000000-aa.npz.11111111.tmp"
    old.write_bytes(b"x")
    young.write_bytes(b"x")
    os.utime(old, (time.time() - 7200, time.time() - 7200))
    capsys.readouterr()

    assert main(["memory", "inspect", str(memory)]) == 0  # the store itself is intact
    out = capsys.readouterr().out
    orphans = [line.removeprefix("orphan file: ") for line in out.splitlines() if line.startswith("orphan")]
    assert len(orphans) == 5 and sum(name.startswith(("images/0", "masks/0")) for name in orphans) == 2
    assert f"`ram-drake memory repair {memory}` removes them" in out

    assert main(["memory", "repair", str(memory)]) == 0
    assert f"removed 4 orphan files from {memory} (1 records)" in capsys.readouterr().out
    store = MemoryStore.open(memory)
    assert store.orphan_files() == [young.relative_to(memory).as_posix()]  # a cache may be being written
    assert store.load_image(store.records()[0]).shape == (HEIGHT, WIDTH, 3)


def test_inspect_into_a_closed_pipe_ends_without_a_traceback(tmp_path):
    write_image_and_mask(tmp_path)
    memory = tmp_path / "memory"
    for number in range(30):
        main(["memory", "add-custom", str(memory), "--image", str(tmp_path / "photo.png"), "--task",
              f"task number {number}", "--object", "drawer", "--start", "1,1", "--end", "5,5"])  # fmt: skip
    reader = subprocess.Popen(
        [sys.executable, "-m", "ram_drake.cli", "memory", "inspect", str(memory)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    reader.stdout.close()  # as `| head` does once it has its lines
    err = reader.stderr.read().decode()
    assert reader.wait() == 1
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
