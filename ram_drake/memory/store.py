"""The affordance memory on disk: a directory a user can inspect, copy and version.

Layout of a store rooted at ROOT::

    ROOT/store.json                  {"format": "ram_drake-affordance-memory", "schema_version": 1}
    ROOT/records.jsonl               the records table: one JSON object per line, in append order
    ROOT/images/<id>.png             I_S, the record's RGB image
    ROOT/masks/<id>.png              its object mask (8-bit, 255 = object)
    ROOT/features/<namespace>/<id>.npz          per-record feature caches (named float arrays)
    ROOT/features/<namespace>/index-<name>.npz  an index: record ids + one (N, D) matrix
    ROOT/features/<namespace>/pack-<name>.npz   a pack: record ids + its generation; its arrays
    ROOT/features/<namespace>/pack-<name>-<generation>.<array>.npy  (N, ...) raw, memory-mapped
    ROOT/.lock                       the writers' lock file (fcntl.flock)

A row of records.jsonl (see `_record_to_row`)::

    {"id": "000003-ab12cd34", "task": "open the drawer", "object_name": "drawer", "source": "robot",
     "waypoints": [[u0, v0], [u1, v1], ...], "image_path": "images/000003-ab12cd34.png",
     "mask_path": "masks/000003-ab12cd34.png", "image_size": [width, height],
     "camera": {"intrinsics": {"width":..., "height":..., "fx":..., "fy":..., "cx":..., "cy":...},
                "X_WC": [[...4x4...]] or null} or null,
     "provenance": {...}}

Waypoints are (u, v) pixels of the record's image, u right, v down; waypoints[0] is the contact.

Why appends are atomic. The table is an append-only log, and a record exists exactly when its line,
terminated by a newline, is in records.jsonl:

1. under an exclusive flock on ROOT/.lock (one writer at a time, across processes), the writer
   re-reads the table and cuts off a torn last line (one without its newline) left by a writer that
   was killed;
2. it writes the image and the mask to temporary names, fsyncs them and os.replace()s them to
   images/<id>.png and masks/<id>.png, so they are complete before anything refers to them;
3. it appends the record's line, newline last, with O_APPEND writes, then fsyncs the table.

A process killed at any instant therefore leaves every earlier line intact; at worst it leaves
orphan image files or temporary files (step 2) or a torn last line (step 3): `orphan_files()` lists
those files and `repair()` removes them and the torn line (`ram-drake memory inspect` / `repair`).
Readers ignore a last line that has no newline, so a reader running while a writer appends never
sees a half-written record. Rewriting the
whole table to a temporary file and os.replace()-ing it would be as safe but costs O(N) per append.
Feature caches and indexes are single files written to a temporary name and os.replace()d. A
pack's arrays are written under a new generation's names before pack-<name>.npz names that
generation, so a reader sees the old pack or the new one, never a mix.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import time
import uuid
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ram_drake.fields import check_fields
from ram_drake.geometry import CameraIntrinsics, GeometryError
from ram_drake.memory.record import SOURCES, AffordanceRecord, CameraInfo, RecordError

STORE_FORMAT = "ram_drake-affordance-memory"
SCHEMA_VERSION = 1
STORE_FILE = "store.json"
TABLE_FILE = "records.jsonl"
LOCK_FILE = ".lock"
IMAGES_DIR = "images"
MASKS_DIR = "masks"
FEATURES_DIR = "features"

_REQUIRED_FIELDS = (
    "id",
    "task",
    "object_name",
    "source",
    "waypoints",
    "image_path",
    "mask_path",
    "image_size",
)
_OPTIONAL_FIELDS = ("camera", "provenance")
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_ARRAY_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INTRINSICS_FIELDS = ("width", "height", "fx", "fy", "cx", "cy")


class MemoryStoreError(ValueError):
    """The store directory, its table or one of its files is missing or malformed; says which and how."""


class UnknownRecordError(MemoryStoreError, KeyError):
    """No record with the requested id is in the store."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0])


class MemoryStore:
    """An affordance memory directory (see the module docstring for its layout and guarantees).

    Open with `MemoryStore.open(path)`; `records()` are held in memory in append order and refreshed
    by every `append()` (open the store again to see what other processes appended).
    """

    def __init__(self, root: Path, records: list[AffordanceRecord]) -> None:
        self._root = root
        self._records = records
        self._by_id = {record.record_id: record for record in records}

    # ----------------------------------------------------------------------------------------------
    # Opening

    @classmethod
    def open(cls, path: str | os.PathLike, create: bool = False, check_files: bool = True) -> MemoryStore:
        """Open the store at `path`.

        create: make the directory layout if `path` does not exist or is an empty directory.
        check_files: raise MemoryStoreError if any record's image or mask file is missing (pass False
            to open a damaged store for inspection; `missing_files()` then lists them).
        """
        root = Path(path)
        if create:
            _create_layout(root)
        if not root.exists():
            raise MemoryStoreError(
                f"memory store {root} does not exist; create one with MemoryStore.open(path, create=True) "
                f"or `ram-drake memory add-custom {root} ...`"
            )
        if not root.is_dir():
            raise MemoryStoreError(f"memory store {root} is a file, not a directory")
        _check_store_file(root)
        store = cls(root, _read_table(root / TABLE_FILE))
        if check_files:
            missing = store.missing_files()
            if missing:
                shown = "; ".join(missing[:5]) + (
                    f"; and {len(missing) - 5} more" if len(missing) > 5 else ""
                )
                raise MemoryStoreError(
                    f"memory store {root}: {len(missing)} referenced file(s) are missing: {shown}. Restore "
                    f"them, or inspect the store with `ram-drake memory inspect {root}`"
                )
        return store

    # ----------------------------------------------------------------------------------------------
    # Reading records

    @property
    def root(self) -> Path:
        return self._root

    def __len__(self) -> int:
        return len(self._records)

    def records(self) -> list[AffordanceRecord]:
        """All records in append order."""
        return list(self._records)

    def get(self, record_id: str) -> AffordanceRecord:
        try:
            return self._by_id[record_id]
        except KeyError:
            raise UnknownRecordError(
                f"no record {record_id!r} in memory store {self._root} ({len(self)} records)"
            ) from None

    def tasks(self) -> list[str]:
        """Distinct task texts, sorted."""
        return sorted({record.task for record in self._records})

    def missing_files(self) -> list[str]:
        """Image or mask files referenced by records but absent, as 'record id: path' strings."""
        missing = []
        for record in self._records:
            for relative in (record.image_path, record.mask_path):
                if not (self._root / relative).is_file():
                    missing.append(f"{record.record_id}: {relative}")
        return missing

    def orphan_files(self) -> list[str]:
        """Files an interrupted writer left behind, relative to the root, sorted: images and masks no
        record refers to and temporary files (.*.tmp) of unfinished writes; `repair()` removes them."""
        return _orphan_files(self._root, self._records)

    def repair(self, temporary_age_s: float = 3600.0) -> list[str]:
        """Remove what interrupted writers left: cut a torn last line off the table and delete the
        orphan files; returns the files deleted.

        Runs under the writers' lock, so no append is under way. Feature caches are written without
        that lock: their temporary files are deleted only once older than temporary_age_s seconds.
        """
        with self._writer_lock():
            self._set_records(_read_table(self._root / TABLE_FILE, truncate_torn_tail=True))
            removed, recent = [], time.time() - temporary_age_s
            for relative in _orphan_files(self._root, self._records):
                path = self._root / relative
                if relative.startswith(f"{FEATURES_DIR}/") and path.stat().st_mtime > recent:
                    continue
                path.unlink(missing_ok=True)
                removed.append(relative)
        return removed

    def load_image(self, record: AffordanceRecord) -> np.ndarray:
        """The record's image I_S as (H, W, 3) uint8 RGB."""
        return self._load_png(record, record.image_path, mode="RGB")

    def load_mask(self, record: AffordanceRecord) -> np.ndarray:
        """The record's object mask as (H, W) bool, object pixels True (non-zero, as every mask reader
        reads them: memory.sources.custom.mask_image_from_bytes)."""
        return self._load_png(record, record.mask_path, mode="L") > 0

    def _load_png(self, record: AffordanceRecord, relative: str, mode: str) -> np.ndarray:
        from PIL import Image, UnidentifiedImageError

        path = self._root / relative
        try:
            with Image.open(path) as image:
                pixels = np.asarray(image.convert(mode))
        except FileNotFoundError:
            raise MemoryStoreError(
                f"record {record.record_id}: file {path} is missing; restore it or remove the record"
            ) from None
        except (UnidentifiedImageError, OSError) as error:
            raise MemoryStoreError(
                f"record {record.record_id}: {path} is not a readable PNG ({error})"
            ) from None
        width, height = record.image_size
        if pixels.shape[:2] != (height, width):
            raise MemoryStoreError(
                f"record {record.record_id}: {path} is {pixels.shape[1]}x{pixels.shape[0]} but the table "
                f"says {width}x{height}"
            )
        return pixels

    # ----------------------------------------------------------------------------------------------
    # Appending

    def append(
        self,
        *,
        task: str,
        object_name: str,
        source: str,
        waypoints: np.ndarray,
        image: np.ndarray,
        mask: np.ndarray,
        camera: CameraInfo | None = None,
        provenance: dict[str, Any] | None = None,
    ) -> AffordanceRecord:
        """Validate and append one record atomically (see the module docstring); returns it.

        waypoints: (K >= 2, 2) pixels (u, v) in `image`, waypoints[0] the contact.
        image: (H, W, 3) uint8 RGB. mask: (H, W) bool (or 0/1), True on the object.
        camera: intrinsics (and X_WC, the camera pose in the world) of the camera that took `image`.
        provenance: JSON-serialisable description of where the record came from.
        """
        image, mask = _checked_image_and_mask(image, mask)
        height, width = mask.shape
        provenance = dict(provenance or {})
        try:
            json.dumps(provenance, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise MemoryStoreError(
                f"provenance must be JSON-serialisable (plain str/int/float/bool/list/dict), got: {error}"
            ) from None
        if camera is not None:
            _check_camera(camera, width, height)
        with self._writer_lock():
            records = _read_table(self._root / TABLE_FILE, truncate_torn_tail=True)
            self._set_records(records)
            record_id = f"{len(records):06d}-{uuid.uuid4().hex[:8]}"
            try:
                record = AffordanceRecord(
                    record_id=record_id,
                    task=task,
                    object_name=object_name,
                    source=source,
                    waypoints=waypoints,
                    image_path=f"{IMAGES_DIR}/{record_id}.png",
                    mask_path=f"{MASKS_DIR}/{record_id}.png",
                    image_size=(width, height),
                    camera=camera,
                    provenance=provenance,
                )
                line = json.dumps(_record_to_row(record), allow_nan=False)
            except (RecordError, TypeError, ValueError) as error:  # ValueError: NaN or inf in the row
                raise MemoryStoreError(f"cannot append: {error}") from None
            for directory in (IMAGES_DIR, MASKS_DIR):
                (self._root / directory).mkdir(exist_ok=True)
            _write_png_atomically(self._root / record.image_path, image)
            _write_png_atomically(self._root / record.mask_path, mask.astype(np.uint8) * 255)
            _append_line(self._root / TABLE_FILE, line)
            self._set_records([*records, record])
        return record

    @contextmanager
    def _writer_lock(self) -> Iterator[None]:
        with open(self._root / LOCK_FILE, "a+b") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _set_records(self, records: list[AffordanceRecord]) -> None:
        self._records = records
        self._by_id = {record.record_id: record for record in records}

    # ----------------------------------------------------------------------------------------------
    # Feature caches and indexes (the store knows no backends: namespaces are chosen by the caller)

    def read_features(
        self, namespace: str, record_id: str, names: Sequence[str] | None = None
    ) -> dict[str, np.ndarray] | None:
        """The named arrays cached for a record in `namespace` (only those of `names` that it holds,
        when given: the others are not read), or None if none are cached."""
        self.get(record_id)
        path = self._feature_dir(namespace) / f"{record_id}.npz"
        return _read_npz(path, names) if path.is_file() else None

    def write_features(self, namespace: str, record_id: str, arrays: dict[str, np.ndarray]) -> None:
        """Cache named numeric arrays for a record in `namespace` (atomic; replaces an earlier cache)."""
        self.get(record_id)
        _write_npz_atomically(self._feature_dir(namespace, create=True) / f"{record_id}.npz", arrays)

    def read_index(self, namespace: str, name: str) -> tuple[list[str], np.ndarray] | None:
        """An index written by `write_index`: (record ids, (N, D) matrix), or None if absent."""
        path = self._feature_dir(namespace) / f"index-{_checked_name(name, 'index name')}.npz"
        arrays = _read_npz_holding(path, ("record_ids", "matrix"), "index")
        if arrays is None:
            return None
        record_ids, matrix = [str(i) for i in arrays["record_ids"]], arrays["matrix"]
        if matrix.ndim != 2 or matrix.shape[0] != len(record_ids):
            raise MemoryStoreError(
                f"index {path}: matrix is {matrix.shape} for {len(record_ids)} record ids; rebuild the index"
            )
        return record_ids, matrix

    def write_index(self, namespace: str, name: str, record_ids: list[str], matrix: np.ndarray) -> None:
        """Store an index: row i of the (N, D) float matrix belongs to record_ids[i] (atomic)."""
        path = self._feature_dir(namespace, create=True) / f"index-{_checked_name(name, 'index name')}.npz"
        record_ids = list(record_ids)
        for record_id in record_ids:
            self.get(record_id)
        if len(set(record_ids)) != len(record_ids):
            raise MemoryStoreError(f"index {name!r}: record ids must be unique")
        matrix = np.asarray(matrix)
        if matrix.ndim != 2 or matrix.shape[0] != len(record_ids):
            raise MemoryStoreError(
                f"index {name!r}: matrix must be (N, D) with N = {len(record_ids)} record ids, "
                f"got {matrix.shape}"
            )
        _write_npz_atomically(path, {"record_ids": np.array(record_ids, dtype=str), "matrix": matrix})

    def write_pack(
        self,
        namespace: str,
        name: str,
        record_ids: list[str],
        layout: dict[str, tuple[tuple[int, ...], Any]],
        rows: Iterable[dict[str, np.ndarray]],
    ) -> None:
        """Store a pack: arrays (N, *shape) of dtype for layout's names, row i of each from the i-th
        of rows (one per record id), filled on disk as they come (a pack may be larger than memory).
        Replaces an earlier pack of that name atomically; its files are deleted after. Writers of
        packs (and of records) take turns under the writers' lock: two processes caching the same
        store leave the last one's pack."""
        record_ids = list(record_ids)
        if not record_ids:
            raise MemoryStoreError(f"pack {name!r}: give at least one record id")
        for record_id in record_ids:
            self.get(record_id)
        for array in layout:
            _checked_name(array, "array name")
        with self._writer_lock():
            directory = self._feature_dir(namespace, create=True)
            stem = f"pack-{_checked_name(name, 'pack name')}"
            generation = uuid.uuid4().hex[:12]
            temporaries = {array: directory / f".{stem}-{generation}.{array}.npy.tmp" for array in layout}
            try:
                maps = {
                    array: np.lib.format.open_memmap(
                        temporaries[array], "w+", np.dtype(dtype), (len(record_ids), *shape)
                    )
                    for array, (shape, dtype) in layout.items()
                }
                count = 0
                for index, row in enumerate(rows):
                    if index >= len(record_ids):
                        raise MemoryStoreError(
                            f"pack {name!r}: more rows than the {len(record_ids)} record ids"
                        )
                    for array, values in row.items():
                        maps[array][index] = values
                    count = index + 1
                if count != len(record_ids):
                    raise MemoryStoreError(f"pack {name!r}: {count} rows for {len(record_ids)} record ids")
                for values in maps.values():
                    values.flush()
                maps.clear()  # unmaps them
                for array, path in temporaries.items():
                    with open(path, "rb+") as file:
                        os.fsync(file.fileno())
                    os.replace(path, directory / f"{stem}-{generation}.{array}.npy")
            finally:
                for path in temporaries.values():
                    path.unlink(missing_ok=True)
            _write_npz_atomically(
                directory / f"{stem}.npz",
                {"record_ids": np.array(record_ids, dtype=str), "generation": np.array(generation)},
            )
            for path in _stale_pack_arrays(directory):
                path.unlink(missing_ok=True)

    def read_pack(self, namespace: str, name: str) -> tuple[list[str], dict[str, np.ndarray]] | None:
        """A pack written by `write_pack`: (record ids, its arrays memory-mapped copy-on-write: rows
        are read from disk as they are indexed, and writing to them changes nothing on disk), or
        None if absent."""
        directory = self._feature_dir(namespace)
        stem = f"pack-{_checked_name(name, 'pack name')}"
        path = directory / f"{stem}.npz"
        description = _read_npz_holding(path, ("record_ids", "generation"), "pack")
        if description is None:
            return None
        record_ids = [str(i) for i in description["record_ids"]]
        generation = str(description["generation"])
        arrays = {}
        for file in sorted(directory.glob(f"{stem}-{generation}.*.npy")):
            array = file.name[len(f"{stem}-{generation}.") : -len(".npy")]
            try:
                arrays[array] = np.load(file, mmap_mode="c", allow_pickle=False)
            except (ValueError, OSError) as error:
                raise MemoryStoreError(
                    f"{file} is not a readable .npy ({error}); delete {path} to rebuild"
                ) from None
            if arrays[array].shape[:1] != (len(record_ids),):
                raise MemoryStoreError(
                    f"{file} has {arrays[array].shape[0]} rows for {len(record_ids)} record ids; "
                    f"delete {path} to rebuild"
                )
        if not arrays:
            raise MemoryStoreError(
                f"pack {path} names generation {generation} but its arrays are missing; delete it to rebuild"
            )
        return record_ids, arrays

    def feature_namespaces(self) -> list[str]:
        """Namespaces that hold feature caches or indexes, sorted."""
        directory = self._root / FEATURES_DIR
        if not directory.is_dir():
            return []
        return sorted(
            path.name for path in directory.iterdir() if path.is_dir() and _SAFE_NAME.match(path.name)
        )

    def _feature_dir(self, namespace: str, create: bool = False) -> Path:
        directory = self._root / FEATURES_DIR / _checked_name(namespace, "feature namespace")
        if create:
            directory.mkdir(parents=True, exist_ok=True)
        return directory


# --------------------------------------------------------------------------------------------------
# The directory layout and store.json


def _create_layout(root: Path) -> None:
    if root.exists() and not root.is_dir():
        raise MemoryStoreError(f"cannot create memory store {root}: it is a file")
    if root.is_dir() and not (root / STORE_FILE).exists() and any(root.iterdir()):
        raise MemoryStoreError(
            f"cannot create a memory store in {root}: the directory is not empty and has no {STORE_FILE}; "
            f"choose a new or empty directory"
        )
    for directory in (root, root / IMAGES_DIR, root / MASKS_DIR, root / FEATURES_DIR):
        directory.mkdir(parents=True, exist_ok=True)
    if not (root / STORE_FILE).exists():
        description = {"format": STORE_FORMAT, "schema_version": SCHEMA_VERSION}
        _write_bytes_atomically(root / STORE_FILE, (json.dumps(description, indent=2) + "\n").encode())
    (root / TABLE_FILE).touch(exist_ok=True)


def _orphan_files(root: Path, records: list[AffordanceRecord]) -> list[str]:
    referenced = {path for record in records for path in (record.image_path, record.mask_path)}
    orphans = [
        f"{directory}/{path.name}"
        for directory in (IMAGES_DIR, MASKS_DIR)
        if (root / directory).is_dir()
        for path in (root / directory).iterdir()
        if path.is_file() and f"{directory}/{path.name}" not in referenced
    ]
    temporaries = [*root.glob(".*.tmp"), *root.glob(f"{FEATURES_DIR}/*/.*.tmp")]
    stale = [path for directory in root.glob(f"{FEATURES_DIR}/*") for path in _stale_pack_arrays(directory)]
    orphans += [path.relative_to(root).as_posix() for path in [*temporaries, *stale] if path.is_file()]
    return sorted(orphans)


def _stale_pack_arrays(directory: Path) -> list[Path]:
    """Pack arrays of a feature directory that no pack-<name>.npz names (an earlier generation, or
    one whose writer died before naming it)."""
    current = set()
    for description in directory.glob("pack-*.npz"):
        try:
            current.add(f"{description.stem}-{_read_npz(description)['generation']}.")
        except (MemoryStoreError, KeyError):
            continue
    return [
        path
        for path in directory.glob("pack-*.npy")
        if not any(path.name.startswith(prefix) for prefix in current)
    ]


def _check_store_file(root: Path) -> None:
    path = root / STORE_FILE
    if not path.is_file():
        raise MemoryStoreError(
            f"{root} is not a memory store: {STORE_FILE} is missing (create a store with "
            f"MemoryStore.open(path, create=True) in a new directory)"
        )
    try:
        description = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise MemoryStoreError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(description, dict) or description.get("format") != STORE_FORMAT:
        raise MemoryStoreError(f"{path}: field 'format' must be {STORE_FORMAT!r}")
    version = description.get("schema_version")
    if version != SCHEMA_VERSION:
        raise MemoryStoreError(
            f"{path}: schema_version {version!r} is not supported; "
            f"this ram_drake reads schema {SCHEMA_VERSION}"
        )
    if not (root / TABLE_FILE).is_file():
        raise MemoryStoreError(f"memory store {root}: the records table {TABLE_FILE} is missing")


# --------------------------------------------------------------------------------------------------
# The records table


def _read_table(path: Path, truncate_torn_tail: bool = False) -> list[AffordanceRecord]:
    """Parse records.jsonl; a last line without its newline is a torn append and is ignored.

    truncate_torn_tail (writers only, under the lock): also cut the torn line off the file.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MemoryStoreError(f"the records table {path} is missing") from None
    *lines, torn_tail = data.split(b"\n")
    if torn_tail and truncate_torn_tail:
        with open(path, "r+b") as table:
            table.truncate(len(data) - len(torn_tail))
            os.fsync(table.fileno())
    records: list[AffordanceRecord] = []
    seen: set[str] = set()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        where = f"{path}, line {number}"
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise MemoryStoreError(
                f"{where}: not valid JSON ({error}); the records table is corrupt"
            ) from None
        record = _row_to_record(row, where)
        if record.record_id in seen:
            raise MemoryStoreError(f"{where}: record id {record.record_id!r} appears twice")
        seen.add(record.record_id)
        records.append(record)
    return records


def _append_line(path: Path, line: str) -> None:
    data = (line + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        while data:
            data = data[os.write(fd, data) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def _record_to_row(record: AffordanceRecord) -> dict[str, Any]:
    camera = None
    if record.camera is not None:
        intrinsics = record.camera.intrinsics
        camera = {
            "intrinsics": {
                name: (int if name in ("width", "height") else float)(getattr(intrinsics, name))
                for name in _INTRINSICS_FIELDS
            },
            "X_WC": None if record.camera.X_WC is None else np.asarray(record.camera.X_WC).tolist(),
        }
    return {
        "id": record.record_id,
        "task": record.task,
        "object_name": record.object_name,
        "source": record.source,
        "waypoints": record.waypoints.tolist(),
        "image_path": record.image_path,
        "mask_path": record.mask_path,
        "image_size": list(record.image_size),
        "camera": camera,
        "provenance": record.provenance,
    }


def _row_to_record(row: Any, where: str) -> AffordanceRecord:
    """Validate one parsed row of the table; errors name the place (file, line) and the field."""
    # The schema version in the message: an unknown field may be one of another version's rows.
    check_fields(
        row,
        _REQUIRED_FIELDS,
        _OPTIONAL_FIELDS,
        f"{where} (schema version {SCHEMA_VERSION})",
        MemoryStoreError,
    )
    for name in ("id", "task", "object_name", "source", "image_path", "mask_path"):
        if not isinstance(row[name], str):
            raise MemoryStoreError(f"{where}: field {name!r} must be a string, got {row[name]!r}")
    if not _SAFE_NAME.match(row["id"]):
        raise MemoryStoreError(f"{where}: field 'id' {row['id']!r} is not a valid record id")
    if row["source"] not in SOURCES:
        raise MemoryStoreError(f"{where}: field 'source' must be one of {SOURCES}, got {row['source']!r}")
    for name in ("image_path", "mask_path"):
        relative = Path(row[name])
        if relative.is_absolute() or ".." in relative.parts:
            raise MemoryStoreError(
                f"{where}: field {name!r} must be a path inside the store, got {row[name]!r}"
            )
    size = row["image_size"]
    if not (isinstance(size, list) and len(size) == 2 and all(_is_int(n) and n > 0 for n in size)):
        raise MemoryStoreError(f"{where}: field 'image_size' must be [width, height] positive integers")
    waypoints = row["waypoints"]
    if not (isinstance(waypoints, list) and all(_is_point(p) for p in waypoints)):
        raise MemoryStoreError(f"{where}: field 'waypoints' must be a list of [u, v] numbers")
    provenance = row.get("provenance") or {}
    if not isinstance(provenance, dict):
        raise MemoryStoreError(f"{where}: field 'provenance' must be an object")
    camera = _row_to_camera(row.get("camera"), where)
    if camera is not None and (camera.intrinsics.width, camera.intrinsics.height) != tuple(size):
        raise MemoryStoreError(
            f"{where}: field 'camera.intrinsics' describes another image size than 'image_size'"
        )
    try:
        return AffordanceRecord(
            record_id=row["id"],
            task=row["task"],
            object_name=row["object_name"],
            source=row["source"],
            waypoints=np.array(waypoints, dtype=float).reshape(-1, 2),
            image_path=row["image_path"],
            mask_path=row["mask_path"],
            image_size=(int(size[0]), int(size[1])),
            camera=camera,
            provenance=provenance,
        )
    except RecordError as error:
        raise MemoryStoreError(f"{where}: {error}") from None


def _row_to_camera(camera: Any, where: str) -> CameraInfo | None:
    if camera is None:
        return None
    if not isinstance(camera, dict) or not isinstance(camera.get("intrinsics"), dict):
        raise MemoryStoreError(f"{where}: field 'camera' must be null or an object with 'intrinsics'")
    values = camera["intrinsics"]
    for name in _INTRINSICS_FIELDS:
        if name in ("width", "height"):
            if not _is_int(values.get(name)):
                raise MemoryStoreError(f"{where}: field 'camera.intrinsics.{name}' must be an integer")
        elif not _is_number(values.get(name)):
            raise MemoryStoreError(f"{where}: field 'camera.intrinsics.{name}' must be a number")
    try:
        intrinsics = CameraIntrinsics(
            values["width"], values["height"], *(float(values[n]) for n in ("fx", "fy", "cx", "cy"))
        )
    except GeometryError as error:
        raise MemoryStoreError(f"{where}: field 'camera.intrinsics': {error}") from None
    X_WC = camera.get("X_WC")
    if X_WC is not None:
        try:
            X_WC = np.array(X_WC, dtype=float)
        except (TypeError, ValueError):
            X_WC = None
        if X_WC is None or X_WC.shape != (4, 4) or not np.all(np.isfinite(X_WC)):
            raise MemoryStoreError(f"{where}: field 'camera.X_WC' must be null or a finite 4x4 matrix")
    return CameraInfo(intrinsics=intrinsics, X_WC=X_WC)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_point(value: Any) -> bool:
    return isinstance(value, list) and len(value) == 2 and all(_is_number(x) for x in value)


# --------------------------------------------------------------------------------------------------
# Validation of what is appended


def _checked_image_and_mask(image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise MemoryStoreError(f"image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
    mask = np.asarray(mask)
    if mask.shape != image.shape[:2]:
        raise MemoryStoreError(f"mask must be (H, W) = {image.shape[:2]} like the image, got {mask.shape}")
    if mask.dtype != bool:
        if not np.all((mask == 0) | (mask == 1)):
            raise MemoryStoreError("mask must be boolean (or 0/1), True on the object")
        mask = mask.astype(bool)
    if not mask.any():
        raise MemoryStoreError("mask is empty: a record needs the object's pixels")
    return image, mask


def _check_camera(camera: CameraInfo, width: int, height: int) -> None:
    if (camera.intrinsics.width, camera.intrinsics.height) != (width, height):
        raise MemoryStoreError(
            f"camera intrinsics describe a {camera.intrinsics.width}x{camera.intrinsics.height} image "
            f"but the image is {width}x{height}"
        )
    if camera.X_WC is not None:
        X_WC = np.asarray(camera.X_WC, dtype=float)
        if X_WC.shape != (4, 4) or not np.all(np.isfinite(X_WC)):
            raise MemoryStoreError(f"camera X_WC must be a finite 4x4 pose, got shape {X_WC.shape}")


def _checked_name(name: str, what: str) -> str:
    if not isinstance(name, str) or not _SAFE_NAME.match(name):
        raise MemoryStoreError(
            f"{what} {name!r} must be letters, digits, '.', '_' or '-' (not starting with '.' or '-')"
        )
    return name


# --------------------------------------------------------------------------------------------------
# Atomic file writes


def _write_bytes_atomically(path: Path, data: bytes) -> None:
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(temporary, "wb") as file:
        file.write(data)
        file.flush()
        os.fsync(file.fileno())
    os.replace(temporary, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def _write_png_atomically(path: Path, pixels: np.ndarray) -> None:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    _write_bytes_atomically(path, buffer.getvalue())


def _write_npz_atomically(path: Path, arrays: dict[str, np.ndarray]) -> None:
    import io

    if not arrays:
        raise MemoryStoreError(f"{path.name}: give at least one named array")
    checked = {}
    for name, array in arrays.items():
        if not isinstance(name, str) or not _ARRAY_NAME.match(name):
            raise MemoryStoreError(f"array name {name!r} must be an identifier (letters, digits, '_')")
        array = np.asarray(array)
        if array.dtype.kind not in "biufU":
            raise MemoryStoreError(f"array {name!r} has dtype {array.dtype}; store numeric arrays only")
        checked[name] = array
    buffer = io.BytesIO()
    np.savez(buffer, **checked)
    _write_bytes_atomically(path, buffer.getvalue())


def _read_npz_holding(path: Path, names: tuple[str, ...], what: str) -> dict[str, np.ndarray] | None:
    """The arrays of an index or pack description, which must be exactly `names`; None if absent."""
    if not path.is_file():
        return None
    arrays = _read_npz(path)
    if set(arrays) != set(names):
        raise MemoryStoreError(
            f"{what} {path} must hold arrays {' and '.join(map(repr, names))}, has {sorted(arrays)}"
        )
    return arrays


def _read_npz(path: Path, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an .npz (those of `names` it holds, when given)."""
    import zipfile

    try:
        arrays = np.load(path, allow_pickle=False)
        if not isinstance(arrays, np.lib.npyio.NpzFile):
            raise ValueError("it holds a single .npy array, not named arrays")
        with arrays:
            return {name: arrays[name] for name in arrays.files if names is None or name in names}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as error:
        raise MemoryStoreError(
            f"{path} is not a readable .npz ({error}); delete it to rebuild the cache"
        ) from None
