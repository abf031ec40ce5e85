"""The on-disk affordance memory: round trips, schema validation, crash safety, concurrent readers."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ram_drake.geometry import CameraIntrinsics
from ram_drake.memory import store as store_module
from ram_drake.memory.record import CameraInfo
from ram_drake.memory.store import MemoryStore, MemoryStoreError, UnknownRecordError

REPO_ROOT = Path(__file__).resolve().parents[1]


def small_record_inputs(seed: int = 0, width: int = 12, height: int = 9) -> dict:
    """What append() takes, for a random small image with a rectangular object."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    mask = np.zeros((height, width), dtype=bool)
    mask[2:7, 3:10] = True
    return dict(
        task="open the drawer",
        object_name="drawer",
        source="custom",
        waypoints=np.array([[4.25, 3.5], [6.0, 4.0], [8.5, 4.75]]),
        image=image,
        mask=mask,
    )


def test_round_trip_of_records_images_masks_and_camera(tmp_path):
    store = MemoryStore.open(tmp_path / "memory", create=True)
    camera = CameraInfo(CameraIntrinsics(12, 9, 10.0, 11.0, 5.5, 4.0), X_WC=np.diag([1.0, -1.0, -1.0, 1.0]))
    first = store.append(**small_record_inputs(0), camera=camera, provenance={"episode": "e1", "frame": 3})
    second_inputs = small_record_inputs(1) | {
        "task": "pick up the mug",
        "object_name": "mug",
        "source": "hoi",
    }
    second = store.append(**second_inputs)

    reopened = MemoryStore.open(tmp_path / "memory")
    assert len(reopened) == 2
    assert [r.record_id for r in reopened.records()] == [first.record_id, second.record_id]
    assert reopened.tasks() == ["open the drawer", "pick up the mug"]
    loaded = reopened.get(first.record_id)
    np.testing.assert_array_equal(loaded.waypoints, small_record_inputs(0)["waypoints"])
    assert loaded.image_size == (12, 9)
    assert loaded.provenance == {"episode": "e1", "frame": 3}
    assert loaded.camera.intrinsics == camera.intrinsics
    np.testing.assert_array_equal(loaded.camera.X_WC, camera.X_WC)
    assert reopened.get(second.record_id).camera is None
    np.testing.assert_array_equal(reopened.load_image(loaded), small_record_inputs(0)["image"])
    mask = reopened.load_mask(loaded)
    assert mask.dtype == bool
    np.testing.assert_array_equal(mask, small_record_inputs(0)["mask"])
    assert (tmp_path / "memory" / loaded.image_path).is_file()


def test_record_ids_are_unique_sortable_and_in_append_order(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    ids = [store.append(**small_record_inputs(i)).record_id for i in range(3)]
    assert ids == sorted(ids)
    assert len(set(ids)) == 3
    assert [record_id.split("-")[0] for record_id in ids] == ["000000", "000001", "000002"]


def test_feature_caches_and_indexes_round_trip(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    record = store.append(**small_record_inputs())
    assert store.read_features("default-1a2b3c4d", record.record_id) is None
    features = {"pixels": np.arange(12, dtype=np.float16).reshape(4, 3), "uv": np.ones((4, 2))}
    store.write_features("default-1a2b3c4d", record.record_id, features)
    read = MemoryStore.open(tmp_path).read_features("default-1a2b3c4d", record.record_id)
    assert set(read) == {"pixels", "uv"}
    assert read["pixels"].dtype == np.float16
    np.testing.assert_array_equal(read["pixels"], features["pixels"])
    only = store.read_features("default-1a2b3c4d", record.record_id, ["uv", "absent"])
    assert set(only) == {"uv"}  # only the names asked for are read; one not cached is left out

    assert store.read_index("default-1a2b3c4d", "global") is None
    matrix = np.random.default_rng(0).normal(size=(1, 5)).astype(np.float32)
    store.write_index("default-1a2b3c4d", "global", [record.record_id], matrix)
    ids, read_matrix = store.read_index("default-1a2b3c4d", "global")
    assert ids == [record.record_id]
    np.testing.assert_array_equal(read_matrix, matrix)
    assert store.feature_namespaces() == ["default-1a2b3c4d"]


def test_a_pack_is_replaced_whole_or_not_at_all(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    ids = [store.append(**small_record_inputs(seed)).record_id for seed in range(3)]
    layout = {"x": ((2, 4), np.float16), "n": ((), np.int32)}
    rows = [{"x": np.full((2, 4), i, np.float16), "n": i} for i in range(3)]
    assert store.read_pack("ns", "p") is None
    store.write_pack("ns", "p", ids, layout, rows)
    read_ids, arrays = store.read_pack("ns", "p")
    assert read_ids == ids and arrays["x"].shape == (3, 2, 4) and arrays["x"].dtype == np.float16
    np.testing.assert_array_equal(arrays["n"], [0, 1, 2])
    arrays["x"][0] = 7  # copy-on-write: the file does not change
    assert store.read_pack("ns", "p")[1]["x"][0].max() == 0
    # A writer that fails (too few rows) leaves the earlier pack and no file behind.
    with pytest.raises(MemoryStoreError, match="2 rows for 3 record ids"):
        store.write_pack("ns", "p", ids, layout, rows[:2])
    np.testing.assert_array_equal(store.read_pack("ns", "p")[1]["n"], [0, 1, 2])
    assert store.orphan_files() == []
    # A writer killed after its arrays but before naming them leaves arrays repair removes.
    generation_files = sorted(p.name for p in (tmp_path / "features" / "ns").glob("pack-p-*.npy"))
    for name in generation_files:
        (tmp_path / "features" / "ns" / name.replace("pack-p-", "pack-p-dead")).write_bytes(b"x")
    assert len(store.orphan_files()) == 2
    assert len(store.repair(temporary_age_s=0.0)) == 2 and store.read_pack("ns", "p")[0] == ids


def test_feature_and_index_inputs_are_validated(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    record = store.append(**small_record_inputs())
    with pytest.raises(UnknownRecordError, match="no record 'nope'"):
        store.write_features("ns", "nope", {"x": np.zeros(2)})
    with pytest.raises(MemoryStoreError, match="namespace '../escape'"):
        store.write_features("../escape", record.record_id, {"x": np.zeros(2)})
    with pytest.raises(MemoryStoreError, match="numeric"):
        store.write_features("ns", record.record_id, {"x": np.array([object()])})
    with pytest.raises(MemoryStoreError, match="N = 1 record ids"):
        store.write_index("ns", "global", [record.record_id], np.zeros((2, 3)))
    (tmp_path / "features" / "ns").mkdir(parents=True, exist_ok=True)
    (tmp_path / "features" / "ns" / f"{record.record_id}.npz").write_bytes(b"not a zip")
    with pytest.raises(MemoryStoreError, match="not a readable .npz"):
        store.read_features("ns", record.record_id)


def test_get_of_unknown_id_is_a_key_error(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    with pytest.raises(KeyError):
        store.get("000000-deadbeef")
    with pytest.raises(MemoryStoreError, match="no record '000000-deadbeef'"):
        store.get("000000-deadbeef")


def test_opening_a_missing_or_foreign_directory_says_how_to_fix_it(tmp_path):
    with pytest.raises(MemoryStoreError, match="does not exist; create one"):
        MemoryStore.open(tmp_path / "absent")
    with pytest.raises(MemoryStoreError, match="store.json is missing"):
        MemoryStore.open(tmp_path)
    (tmp_path / "someone-elses-file.txt").write_text("hello")
    with pytest.raises(MemoryStoreError, match="not empty"):
        MemoryStore.open(tmp_path, create=True)


def test_store_json_with_another_schema_version_is_rejected(tmp_path):
    MemoryStore.open(tmp_path, create=True)
    (tmp_path / "store.json").write_text(
        json.dumps({"format": "ram_drake-affordance-memory", "schema_version": 7})
    )
    with pytest.raises(MemoryStoreError, match="schema_version 7 is not supported"):
        MemoryStore.open(tmp_path)


def edit_first_row(root: Path, edit) -> None:
    table = root / "records.jsonl"
    rows = [json.loads(line) for line in table.read_text().splitlines()]
    edit(rows[0])
    table.write_text("".join(json.dumps(row) + "\n" for row in rows))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda row: row.pop("task"), r"line 1 \(schema version 1\): missing field\(s\) \['task'\]"),
        (lambda row: row.update(source="youtube"), "line 1: field 'source' must be one of"),
        (lambda row: row.update(waypoints=[[1, 2], "x"]), "line 1: field 'waypoints'"),
        (lambda row: row.update(waypoints=[[1, 2]]), "line 1: .*waypoints must be"),
        (lambda row: row.update(waypoints=[[50, 2], [3, 4]]), "line 1: .*contact .* outside"),
        (lambda row: row.update(image_size=[12]), "line 1: field 'image_size'"),
        (lambda row: row.update(image_path="../../etc/passwd"), "line 1: field 'image_path'"),
        (
            lambda row: row.update(camera={"intrinsics": {"width": 12}}),
            "line 1: field 'camera.intrinsics.height'",
        ),
        (
            lambda row: row.update(
                camera={
                    "intrinsics": {"width": 12, "height": 9, "fx": 1, "fy": 1, "cx": 0, "cy": 0},
                    "X_WC": [[1, 0]],
                }
            ),
            "line 1: field 'camera.X_WC'",
        ),
        (lambda row: row.update(colour="red"), r"line 1 \(schema version 1\): unknown field"),
        (
            lambda row: row.update(
                camera={"intrinsics": {"width": 640, "height": 480, "fx": 1, "fy": 1, "cx": 0, "cy": 0}}
            ),
            "line 1: field 'camera.intrinsics' describes another image size",
        ),
        (
            lambda row: row.update(
                camera={"intrinsics": {"width": 12.7, "height": 9, "fx": 1, "fy": 1, "cx": 0, "cy": 0}}
            ),
            "line 1: field 'camera.intrinsics.width' must be an integer",
        ),
        (
            lambda row: row.update(
                camera={
                    "intrinsics": {"width": 12, "height": 9, "fx": 1, "fy": 1, "cx": float("nan"), "cy": 0}
                }
            ),
            "line 1: field 'camera.intrinsics': intrinsics must be finite",
        ),
        (lambda row: row.update(object_name=" "), "line 1: .*object name is empty"),
    ],
)
def test_schema_errors_name_the_line_and_field(tmp_path, edit, message):
    store = MemoryStore.open(tmp_path, create=True)
    store.append(**small_record_inputs())
    edit_first_row(tmp_path, edit)
    with pytest.raises(MemoryStoreError, match=message):
        MemoryStore.open(tmp_path)


def test_corrupt_table_line_is_a_memory_store_error(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    store.append(**small_record_inputs(0))
    store.append(**small_record_inputs(1))
    table = tmp_path / "records.jsonl"
    lines = table.read_bytes().split(b"\n")
    lines[0] = lines[0][:40]  # a complete line (newline kept) that is not JSON: real corruption
    table.write_bytes(b"\n".join(lines))
    with pytest.raises(MemoryStoreError, match=r"records.jsonl, line 1: not valid JSON"):
        MemoryStore.open(tmp_path)


def test_duplicate_ids_are_rejected(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    store.append(**small_record_inputs())
    table = tmp_path / "records.jsonl"
    table.write_text(table.read_text() * 2)
    with pytest.raises(MemoryStoreError, match="line 2: record id .* appears twice"):
        MemoryStore.open(tmp_path)


def test_missing_images_are_reported(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    record = store.append(**small_record_inputs())
    (tmp_path / record.mask_path).unlink()
    with pytest.raises(MemoryStoreError, match=f"1 referenced file.* missing: {record.record_id}: masks/"):
        MemoryStore.open(tmp_path)
    damaged = MemoryStore.open(tmp_path, check_files=False)
    assert damaged.missing_files() == [f"{record.record_id}: {record.mask_path}"]
    with pytest.raises(MemoryStoreError, match="is missing; restore it"):
        damaged.load_mask(record)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"image": np.zeros((9, 12), np.uint8)}, "image must be"),
        ({"mask": np.ones((4, 4), bool)}, "mask must be"),
        ({"mask": np.zeros((9, 12), bool)}, "mask is empty"),
        ({"waypoints": np.array([[100.0, 3.0], [1.0, 1.0]])}, "outside the 12x9 image"),
        ({"waypoints": np.array([[1.0, np.nan], [1.0, 1.0]])}, "NaN"),
        ({"source": "internet"}, "source must be one of"),
        ({"task": "  "}, "task text is empty"),
        ({"object_name": ""}, "object name is empty"),
        ({"provenance": {"frame": np.int64(3)}}, "JSON-serialisable"),
        (
            {"camera": CameraInfo(CameraIntrinsics(640, 480, 1, 1, 0, 0))},
            "640x480 image but the image is 12x9",
        ),
    ],
)
def test_append_validates_before_writing(tmp_path, change, message):
    store = MemoryStore.open(tmp_path, create=True)
    with pytest.raises(MemoryStoreError, match=message):
        store.append(**(small_record_inputs() | change))
    assert len(MemoryStore.open(tmp_path)) == 0
    assert list((tmp_path / "images").iterdir()) == []


def test_a_row_that_cannot_be_serialised_writes_no_file(tmp_path, monkeypatch):
    store = MemoryStore.open(tmp_path, create=True)

    def unserialisable_row(record):
        return {"id": record.record_id, "fx": float("inf")}  # json.dumps(allow_nan=False) refuses it

    monkeypatch.setattr(store_module, "_record_to_row", unserialisable_row)
    with pytest.raises(MemoryStoreError, match="cannot append: Out of range float"):
        store.append(**small_record_inputs())
    assert list((tmp_path / "images").iterdir()) == [] and list((tmp_path / "masks").iterdir()) == []
    assert (tmp_path / "records.jsonl").read_bytes() == b""


def test_records_do_not_share_the_callers_arrays(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    inputs = small_record_inputs()
    X_WC = np.eye(4)
    record = store.append(
        **inputs, camera=CameraInfo(CameraIntrinsics(12, 9, 10.0, 10.0, 5.5, 4.0), X_WC=X_WC)
    )
    inputs["waypoints"][0] = [0.0, 0.0]
    X_WC[0, 3] = 5.0
    np.testing.assert_array_equal(store.get(record.record_id).contact, [4.25, 3.5])
    assert store.get(record.record_id).camera.X_WC[0, 3] == 0.0
    assert not record.waypoints.flags.writeable and not record.camera.X_WC.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        record.waypoints[0, 0] = 1.0


def test_a_feature_cache_holding_a_single_npy_array_is_a_memory_store_error(tmp_path):
    store = MemoryStore.open(tmp_path, create=True)
    record = store.append(**small_record_inputs())
    store.write_features("default", record.record_id, {"pixels": np.ones((2, 3))})
    with open(tmp_path / "features" / "default" / f"{record.record_id}.npz", "wb") as file:
        np.save(file, np.ones((2, 3)))  # .npy content under the .npz name
    with pytest.raises(MemoryStoreError, match="not a readable .npz .*single .npy array"):
        store.read_features("default", record.record_id)


def test_fault_between_file_writes_keeps_earlier_records(tmp_path, monkeypatch):
    store = MemoryStore.open(tmp_path, create=True)
    kept = store.append(**small_record_inputs(0))

    def crash_after_half_a_line(path, line):
        with open(path, "ab") as table:
            table.write(line.encode()[: len(line) // 2])
        raise RuntimeError("killed mid-write")

    monkeypatch.setattr(store_module, "_append_line", crash_after_half_a_line)
    with pytest.raises(RuntimeError, match="killed mid-write"):
        store.append(**small_record_inputs(1))
    monkeypatch.undo()

    reader = MemoryStore.open(tmp_path)  # the torn last line is ignored
    assert [r.record_id for r in reader.records()] == [kept.record_id]
    added = store.append(**small_record_inputs(2))  # the writer cuts the torn line off first
    reopened = MemoryStore.open(tmp_path)
    assert [r.record_id for r in reopened.records()] == [kept.record_id, added.record_id]
    assert (tmp_path / "records.jsonl").read_text().count("\n") == 2


APPEND_LOOP = textwrap.dedent(
    """
    import sys
    import numpy as np
    from ram_drake.memory.store import MemoryStore
    store = MemoryStore.open(sys.argv[1], create=True)
    mask = np.zeros((16, 16), bool)
    mask[4:12, 4:12] = True
    for i in range(int(sys.argv[2])):
        image = np.full((16, 16, 3), i % 256, np.uint8)
        record = store.append(task=f"task {i % 3}", object_name="drawer", source="custom",
                              waypoints=[[5.0, 5.0], [10.0, 10.0]], image=image, mask=mask)
        print(record.record_id, flush=True)
    """
)


def start_append_loop(root: Path, count: int) -> subprocess.Popen:
    env = os.environ | {"PYTHONPATH": str(REPO_ROOT)}
    return subprocess.Popen(
        [sys.executable, "-c", APPEND_LOOP, str(root), str(count)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def test_sigkill_mid_append_leaves_every_acknowledged_record_loadable(tmp_path):
    root = tmp_path / "memory"
    acknowledged: list[str] = []
    for delay in (0.0, 0.013, 0.029):
        writer = start_append_loop(root, 10_000)
        for _ in range(3):  # let it acknowledge a few appends, then kill it at an arbitrary instant
            acknowledged.append(writer.stdout.readline().strip())
        time.sleep(delay)
        writer.send_signal(signal.SIGKILL)
        acknowledged += [line.strip() for line in writer.stdout.read().splitlines()]
        writer.wait()
        store = MemoryStore.open(root)
        ids = [record.record_id for record in store.records()]
        assert ids[: len(acknowledged)] == acknowledged  # all acknowledged, in order
        assert len(ids) <= len(acknowledged) + 1  # at most the one being written when killed
        for record in store.records():
            assert store.load_image(record).shape == (16, 16, 3)
            assert store.load_mask(record).sum() == 64
        # A kill after a line is written but before its id is printed leaves a stored record that was
        # never acknowledged; the next writer appends after it, so carry it over as acknowledged.
        acknowledged = ids


def test_concurrent_writers_are_serialised_by_the_lock(tmp_path):
    root = tmp_path / "memory"
    MemoryStore.open(root, create=True)
    writers = [start_append_loop(root, 15) for _ in range(2)]
    for writer in writers:
        writer.communicate()
        assert writer.returncode == 0
    ids = [record.record_id for record in MemoryStore.open(root).records()]
    assert len(ids) == 30 and len(set(ids)) == 30
    assert [record_id.split("-")[0] for record_id in ids] == [f"{n:06d}" for n in range(30)]


def test_concurrent_reader_never_sees_a_partial_record(tmp_path):
    root = tmp_path / "memory"
    MemoryStore.open(root, create=True)
    writer = start_append_loop(root, 60)
    counts = []
    while writer.poll() is None:
        store = MemoryStore.open(root)  # raises on any half-written line or missing file
        for record in store.records():
            assert record.waypoints.shape == (2, 2)
        counts.append(len(store))
    writer.communicate()
    assert writer.returncode == 0
    assert counts == sorted(counts)
    assert len(MemoryStore.open(root)) == 60
    assert len(counts) > 3
