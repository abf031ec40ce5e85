"""RamPerception: retrieval, 2D transfer and 3D lifting over arrays, with the models loaded once.

This is what the Drake LeafSystems wrap: the constructor loads the feature backend and the memory's
cached features (computing what is missing); each call encodes the target image once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ram_drake.geometry import CameraIntrinsics, ImageCrop, object_crop
from ram_drake.memory.record import AffordanceRecord
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import DenseFeatures, FeatureBackend, check_image, check_mask
from ram_drake.perception.lifting import (
    Affordance3D,
    LiftingConfig,
    lift_affordance,
    lifting_for_contact,
)
from ram_drake.perception.lifting import warm_up as warm_up_lifting
from ram_drake.perception.memory_features import IMD_GRID, MemoryFeatures, MemoryRows, ensure_memory_features
from ram_drake.perception.retrieval import RetrievalConfig, RetrievalResult, retrieve
from ram_drake.perception.threads import single_threaded_blas
from ram_drake.perception.transfer import (
    Affordance2D,
    SourceAffordance,
    SourceChoice,
    TransferConfig,
    choose_source,
    transfer_affordance,
)

# The object-centric view: the mask's box grown by half its size on every side (room for the hand's
# path), resized to 384 pixels on its longer side. ram-drake collect crops its records the same way.
OBJECT_CROP_MARGIN = 0.5
OBJECT_CROP_SIZE = 384


@dataclass
class PerceptionResult:
    """retrieval ranks the memory; record is the one whose affordance was transferred (the best-ranked
    one unless TransferConfig.candidate_records > 1 chose another: source_choice says why). The three
    are None for an affordance source without a memory (the benchmark's random baseline)."""

    retrieval: RetrievalResult | None
    record: AffordanceRecord | None
    source_choice: SourceChoice | None
    affordance_2d: Affordance2D
    affordance_3d: Affordance3D | None  # None when no depth was given
    stage_ms: dict[str, float] = field(default_factory=dict)


class RamPerception:
    """The RAM perception stack over one memory store and one feature backend."""

    def __init__(
        self,
        store,
        backend: FeatureBackend,
        retrieval: RetrievalConfig | None = None,
        transfer: TransferConfig | None = None,
        lifting: LiftingConfig | None = None,
        seed: int = 0,
        progress=None,
        memory: MemoryRows | None = None,
    ):
        """store: a MemoryStore. Missing feature caches are computed here (progress(done, total)).
        memory: the memory's rows as retrieval reads them, when already loaded (e.g. a ScaledMemory
        made from the store's); default: MemoryFeatures(store, backend)."""
        self.store = store
        self.backend = backend
        self.retrieval_config = retrieval or RetrievalConfig()
        self.transfer_config = transfer or TransferConfig()
        self.lifting_config = lifting or LiftingConfig()
        self.seed = seed
        if memory is None:
            ensure_memory_features(store, backend, progress=progress)
            memory = MemoryFeatures(store, backend)
        self.memory = memory
        # Warm the text-embedding cache (queries only embed the instruction), the encoder at the
        # object-centric view's size, lifting's libraries and the thread-pool controller (its first
        # use finds every loaded library: 50 ms): a query should not pay first calls.
        for text in [*memory.tasks, *memory.object_names]:
            backend.text_embedding(text)
        with single_threaded_blas():
            backend.warm_up((OBJECT_CROP_SIZE, OBJECT_CROP_SIZE))
            warm_up_lifting()

    def __call__(
        self,
        rgb: np.ndarray,
        depth: np.ndarray | None,
        intrinsics: CameraIntrinsics | None,
        instruction: str,
        mask: np.ndarray | None = None,
        up_C: np.ndarray | None = None,
        contact: str = "grasp",
    ) -> PerceptionResult:
        """Retrieve, transfer and lift for one target view.

        rgb: (H, W, 3) uint8. depth: (H, W) float metres (0/NaN/inf invalid) or None to stop at 2D.
        mask: (H, W) bool object mask, or None for the whole image. up_C: the world's up in the
        camera frame when the camera's pose is known (lifting estimates it from depth otherwise).
        contact: the kind of contact the task needs, "grasp" or "push" (lifting_for_contact).
        """
        rgb = check_image(rgb)
        mask = check_mask(mask, rgb.shape)
        if depth is not None and intrinsics is None:
            raise PerceptionError("lifting needs the camera intrinsics along with the depth image")
        if depth is not None and np.shape(depth) != rgb.shape[:2]:
            raise PerceptionError(
                f"depth is {np.shape(depth)} but the rgb image is {rgb.shape[:2]}; they must match"
            )
        with single_threaded_blas():  # perception.threads: numpy's BLAS threads would slow torch's
            return self._perceive(rgb, depth, intrinsics, instruction, mask, up_C, contact)

    def _perceive(self, rgb, depth, intrinsics, instruction, mask, up_C, contact) -> PerceptionResult:
        stage_ms: dict[str, float] = {}
        start = time.perf_counter()
        encoded = self.backend.encode(rgb)
        target_embedding = self.backend.embed_encoded(encoded, mask)
        target_grid = encoded.dense(mask, IMD_GRID)
        stage_ms["encode"] = 1e3 * (time.perf_counter() - start)

        start = time.perf_counter()
        retrieval = self.retrieve_records(instruction, target_embedding, target_grid)
        stage_ms["retrieval"] = 1e3 * (time.perf_counter() - start)

        start = time.perf_counter()
        candidates = [
            self.memory.record(record_id)
            for record_id in retrieval.ranked_ids[: max(self.transfer_config.candidate_records, 1)]
        ]
        sources = [self.source_affordance(record) for record in candidates]
        choice = choose_source(sources, encoded, mask, self.transfer_config)
        rng = np.random.default_rng(self.seed)
        chosen = (choice.contacts_uv[choice.index], choice.similarity[choice.index])
        affordance_2d = transfer_affordance(
            sources[choice.index], encoded, mask, rng, self.transfer_config, chosen
        )
        stage_ms["transfer"] = 1e3 * (time.perf_counter() - start)

        affordance_3d = None
        if depth is not None:
            start = time.perf_counter()
            lifting = lifting_for_contact(self.lifting_config, contact)
            affordance_3d = lift_affordance(affordance_2d, depth, intrinsics, self.seed, lifting, mask, up_C)
            stage_ms["lifting"] = 1e3 * (time.perf_counter() - start)
        record = candidates[choice.index]
        return PerceptionResult(retrieval, record, choice, affordance_2d, affordance_3d, stage_ms)

    def retrieve_records(
        self, instruction: str, target_embedding: np.ndarray, target_grid: DenseFeatures
    ) -> RetrievalResult:
        """The memory ranked for this view (hierarchical retrieval); its ranked_ids are the records
        whose transfer is tried. One-shot imitation (perception.oneshot) fixes the record instead."""
        return retrieve(
            self.backend, self.memory, instruction, target_embedding, target_grid, self.retrieval_config
        )

    def source_affordance(self, record: AffordanceRecord) -> SourceAffordance:
        """What transfer needs of a memory record, from the cached features."""
        cached = self.memory.dense(record.record_id)
        return SourceAffordance(
            cached["waypoint_features"], record.waypoints, cached["context_uv"], cached["context_features"]
        )


def perceive_object_centric(
    perception: RamPerception,
    rgb: np.ndarray,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    instruction: str,
    mask: np.ndarray,
    X_WC: np.ndarray | None = None,
    contact: str = "grasp",
) -> tuple[ImageCrop, PerceptionResult]:
    """RAM on a full camera image, as the robot runs it: perceive in the object-centric crop around
    the mask (OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE). The crop's camera keeps the frame C, so 3D
    results need no conversion; 2D results are in the crop's pixels (ImageCrop.from_crop). X_WC:
    the camera's pose (4x4, world z up) when known from the set-up, giving lifting the world's up.
    contact: the kind of contact the task needs ("grasp" or "push")."""
    crop = object_crop(mask, OBJECT_CROP_MARGIN, OBJECT_CROP_SIZE)
    result = perception(
        crop.apply(rgb),
        crop.apply(np.asarray(depth, dtype=np.float32), nearest=True),
        crop.intrinsics(intrinsics),
        instruction,
        crop.apply(mask, nearest=True),
        None if X_WC is None else np.asarray(X_WC, dtype=float)[:3, :3].T @ np.array([0.0, 0.0, 1.0]),
        contact,
    )
    return crop, result
