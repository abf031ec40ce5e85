"""One-shot visual imitation: RAM's transfer and lifting from one demonstration the user names.

The paper's downstream use (section 4.4): show the robot one picture of how to do something and it
does the same on the object in front of it. The demonstration is a memory record (by id), or an
image with two clicks, the contact and where the motion goes (pixels (u, v): u right, v down), and
optionally the object's mask, made into a one-record memory with the same validation as
`ram-drake memory add-custom`. Retrieval is skipped; everything after it (dense transfer of the
contact and the trajectory, the line fit, the lifting to 3D) is RamPerception's own.

    perception = OneShotPerception(MemoryStore.open(MEM), record_id, make_backend("default"))
    result = perception(rgb, depth, intrinsics, "open the drawer", mask)  # a PerceptionResult
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ram_drake.memory.record import AffordanceRecord
from ram_drake.memory.sources.custom import extract_custom_record
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import DenseFeatures, FeatureBackend
from ram_drake.perception.lifting import LiftingConfig
from ram_drake.perception.pipeline import RamPerception
from ram_drake.perception.retrieval import RetrievalResult, parse_instruction
from ram_drake.perception.transfer import TransferConfig


class OneShotPerception(RamPerception):
    """RamPerception whose retrieval is replaced by one fixed record of the store, the demonstration.

    The PerceptionResult is a RAM one: its retrieval names the demonstration as the only candidate
    (task_candidates = [its id], no semantic or geometric ranking, no stage timings), so
    RamPerceptionSystem, the episode diagnostics and the perception panel read it unchanged.
    """

    def __init__(
        self,
        store: MemoryStore,
        record_id: str,
        backend: FeatureBackend,
        transfer: TransferConfig | None = None,
        lifting: LiftingConfig | None = None,
        seed: int = 0,
        progress: Callable[[int, int], None] | None = None,
    ):
        """record_id: the demonstration (UnknownRecordError if the store lacks it). The store's missing
        feature caches are computed here, as for RAM (progress(done, total))."""
        self.demonstration: AffordanceRecord = store.get(record_id)
        super().__init__(store, backend, None, transfer, lifting, seed, progress)

    def demonstration_info(self) -> dict:
        """The demonstration as a result names it (JSON-ready): record id, task, object, source and
        provenance (for an image given on the command line: its path and the two clicks)."""
        record = self.demonstration
        return {
            "record": record.record_id,
            "task": record.task,
            "object": record.object_name,
            "source": record.source,
            "provenance": record.provenance,
        }

    def retrieve_records(
        self, instruction: str, target_embedding: np.ndarray, target_grid: DenseFeatures
    ) -> RetrievalResult:
        """The demonstration alone, whatever the view and the instruction."""
        record = self.demonstration
        return RetrievalResult(
            instruction=parse_instruction(instruction, [record.object_name]),
            matched_tasks=[],
            cross_task=False,
            task_candidates=[record.record_id],
            semantic_scores={},
            semantic_candidates=[],
            best=record,
        )


def add_demonstration_image(
    store: MemoryStore,
    image: np.ndarray,
    instruction: str,
    start_uv: tuple[float, float],
    end_uv: tuple[float, float],
    mask: np.ndarray | None = None,
    image_name: str = "image",
) -> AffordanceRecord:
    """Append a two-click demonstration to `store` (add-custom's validation; SourceDataError says
    what is wrong) and return its record. Its task and object are read off the instruction.

    image: (H, W, 3) uint8 RGB; start_uv: the contact, end_uv: where the motion goes (pixels, u right,
    v down); mask: (H, W) bool object mask, or None for the whole image (then the record's
    provenance says so). Like any custom record it is used as given: an object-centric photo (the
    object filling most of it) transfers best, as RAM perceives an object-centric view.
    """
    parsed = parse_instruction(instruction)
    extracted = extract_custom_record(
        image, parsed.task, parsed.object_name, start_uv, end_uv, mask=mask, image_name=image_name
    )
    return extracted.append_to(store)


def demonstration_store(
    instruction: str,
    demo: str,
    memory: str | Path | None = None,
    start_uv: tuple[float, float] | None = None,
    end_uv: tuple[float, float] | None = None,
    mask_path: str | Path | None = None,
    scratch: str | Path | None = None,
) -> tuple[MemoryStore, str]:
    """The (store, record id) of the demonstration a command line names (`--demo`, `--demo-start`, ...),
    checked before any model loads.

    With start_uv and end_uv, demo is an image file (mask_path its optional object mask), stored as
    a one-record memory in the empty or absent directory `scratch`; without them demo is a record
    id of the memory at `memory`. PerceptionError when the arguments fit neither form,
    UnknownRecordError when the memory lacks the record, SourceDataError for a bad image or clicks.
    """
    from ram_drake.memory.sources.custom import load_mask_image, load_rgb_image

    if (start_uv is None) != (end_uv is None):
        raise PerceptionError("a demonstration image needs both its contact and its end pixel")
    if start_uv is None:
        if mask_path is not None:
            raise PerceptionError("a demonstration mask goes with a demonstration image and its two pixels")
        if memory is None:
            raise PerceptionError(
                f"demonstration {demo!r} is a record id, which needs the memory holding it; or give an "
                "image with its contact and end pixels"
            )
        store = MemoryStore.open(memory)
        return store, store.get(demo).record_id
    if scratch is None:
        raise PerceptionError("a demonstration image needs a scratch directory for its one-record memory")
    if memory is not None:
        raise PerceptionError("a demonstration image replaces the memory: give one or the other")
    image = load_rgb_image(demo)
    mask = None if mask_path is None else load_mask_image(mask_path)
    store = MemoryStore.open(scratch, create=True)
    if len(store):
        raise PerceptionError(f"the demonstration's scratch memory {scratch} is not empty")
    record = add_demonstration_image(store, image, instruction, start_uv, end_uv, mask, image_name=str(demo))
    return store, record.record_id
