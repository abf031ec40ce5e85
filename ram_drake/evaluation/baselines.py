"""The benchmark's methods besides RAM, and RAM's ablations, as settings of one perception stack.

Methods (`ram-drake benchmark --affordance NAME`), all run through the same episode, camera,
segmenter, lifting, grasp planner and controller:
- "ram": RAM's hierarchical retrieval, transfer and lifting (ram_drake.perception.pipeline).
- "roboabc": a Robo-ABC-style baseline as the RAM paper's appendix reimplements it: the memory ranked
  by global image similarity alone (no task retrieval, no semantic filter, no geometric retrieval;
  Robo-ABC used CLIP, here the backend's global embedding), the best record's contact point
  transferred by dense correspondence (no trajectory matching: its direction is the record's own
  post-contact displacement, carried over unchanged), then RAM's 3D lifting. ROBO_ABC_RETRIEVAL and
  ROBO_ABC_TRANSFER are those settings.
- "random": a contact pixel drawn uniformly from the object mask and a direction drawn uniformly from
  the lifting's candidates (RandomAffordance), seeded by the episode seed; needs no memory.
- "oracle": the simulator's ground truth (ram_drake.systems.oracle), an upper bound.
Where2Act and VRB need their trained networks, which cannot be had here; the tables show the paper's
figures for them, from its harness (evaluation.tables).

Ablations of RAM (the paper's Table 3): ABLATIONS maps a name to RetrievalConfig settings; the
feature backends and the memory fraction (Fig. 6) are further variants (evaluation.benchmark).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ram_drake.geometry import CameraIntrinsics, project_points, valid_depth_mask
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.features.base import check_image, check_mask
from ram_drake.perception.lifting import (
    LiftingConfig,
    estimate_support_normal,
    lift_affordance,
    lifting_for_contact,
)
from ram_drake.perception.pipeline import PerceptionResult
from ram_drake.perception.transfer import Affordance2D

METHODS = ("ram", "roboabc", "random", "oracle")
PERCEIVED_METHODS = ("ram", "roboabc")  # the methods that perceive through a memory

# Every record of the memory ranked by cos(v_S, v_T): no task retrieval, no geometric retrieval,
# and the semantic filter reduced to that sort (no image-text term, no threshold, no de-duplication).
ROBO_ABC_RETRIEVAL: dict[str, Any] = {
    "use_task_retrieval": False,
    "use_geometric_retrieval": False,
    "semantic_text_score": False,
    "semantic_threshold": -2.0,  # below any cosine
    "dedup_similarity": 2.0,  # above any cosine
}
ROBO_ABC_TRANSFER: dict[str, Any] = {
    "candidate_records": 1,  # the top-ranked record, no choice among the best few
    "trajectory": "displacement",
    "local_map": "identity",  # the record's displacement from its contact, unchanged
}

# RAM with one part of its retrieval removed (Table 3's rows): RetrievalConfig settings.
ABLATIONS: dict[str, dict[str, Any]] = {
    "full": {},
    "no-task-retrieval": {"use_task_retrieval": False},
    "no-semantic-filter": {"use_semantic_filter": False},
    "no-geometric-retrieval": {"use_geometric_retrieval": False},
    "cross-task": {"cross_task": True},  # the instruction's own task's records withheld
}
MEMORY_FRACTIONS = (0.1, 0.25, 0.5, 0.75, 1.0)  # the data-amount curve (Fig. 6)

PROBE_LENGTH_M = 0.05  # m: the 2D direction shown for a 3D one is the image of this long a segment


class RandomAffordance:
    """The random baseline, with RamPerception's call signature (so RamPerceptionSystem runs it).

    A contact pixel uniform over the object mask's pixels with valid depth; lifting's candidate
    directions at it (normal clusters, their negations, the support's normal) less those it rejects
    as pointing into the support (all of them when it rejects every one); one of them uniformly.
    seed: the episode's seed.
    """

    def __init__(self, seed: int, lifting: LiftingConfig | None = None):
        self.seed = int(seed)
        self.lifting_config = lifting or LiftingConfig()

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
        """A PerceptionResult without retrieval or record (instruction is ignored; contact as for
        RamPerception)."""
        rgb = check_image(rgb)
        mask = check_mask(mask, rgb.shape)
        if depth is None or intrinsics is None:
            raise PerceptionError("the random baseline lifts its contact: it needs depth and intrinsics")
        depth = np.asarray(depth, dtype=np.float32)
        rng = np.random.default_rng(self.seed)
        pixels = np.argwhere(mask & valid_depth_mask(depth))  # (N, 2) rows (v, u)
        if len(pixels) == 0:
            raise PerceptionError("the object mask has no pixel with valid depth: no contact to draw")
        v, u = pixels[rng.integers(len(pixels))]
        contact_uv = np.array([u, v], dtype=float)
        config = lifting_for_contact(self.lifting_config, contact)
        if up_C is None:
            up_C = estimate_support_normal(
                depth, intrinsics, mask, rng, config.support_inlier_m, config.support_trials
            )
        up = np.asarray(up_C, dtype=float) / np.linalg.norm(up_C)
        # Lifting gives the candidates at the contact; the 2D direction it is handed is irrelevant.
        probe = Affordance2D(
            contact_uv, np.array([1.0, 0.0]), contact_uv[None], np.ones(1), np.ones(1, bool), 1, 1.0
        )
        lifted = lift_affordance(probe, depth, intrinsics, self.seed, config, mask, up)
        # None usable (a push drawn on a face that looks up): any candidate, as lifting then takes one.
        choices = np.flatnonzero(lifted.usable) if lifted.usable.any() else np.arange(len(lifted.usable))
        direction_C = lifted.candidates_C[int(rng.choice(choices))]
        lifted = replace(lifted, direction_C=direction_C)
        uv0, uv1 = project_points(
            intrinsics, np.stack([lifted.contact_C, lifted.contact_C + PROBE_LENGTH_M * direction_C])
        )
        delta = uv1 - uv0
        direction_uv = (
            delta / np.linalg.norm(delta) if np.linalg.norm(delta) > 1e-6 else np.array([0.0, -1.0])
        )
        affordance_2d = Affordance2D(
            contact_uv=lifted.contact_uv,
            direction_uv=direction_uv,
            waypoints_uv=np.stack([lifted.contact_uv, lifted.contact_uv + 10.0 * direction_uv]),
            similarity=np.full(2, np.nan),
            inliers=np.ones(2, dtype=bool),
            inlier_count=2,
            inlier_ratio=1.0,
        )
        return PerceptionResult(None, None, None, affordance_2d, lifted)
