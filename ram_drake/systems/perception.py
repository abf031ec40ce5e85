"""RAM perception as a Drake LeafSystem: camera images -> retrieval, transfer, lifting -> WorldAffordance.

The heavy parts (feature backend, memory and its cached features) are loaded once, in the
constructor, by ram_drake.perception.pipeline.RamPerception. The affordance is computed only when
something evaluates the output (the sequencer, once per episode), so the camera renders only then.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from ram_drake.geometry import CameraIntrinsics, transform_points
from ram_drake.messages import WorldAffordance
from ram_drake.perception.pipeline import (
    OBJECT_CROP_MARGIN,
    OBJECT_CROP_SIZE,
    RamPerception,
    perceive_object_centric,
)
from ram_drake.perception.segmentation import LabelSegmenter, ObjectSegmenter, RgbdFrame, SegmentationPrompt

__all__ = ["OBJECT_CROP_MARGIN", "OBJECT_CROP_SIZE", "LabelSegmenter", "RamPerceptionSystem"]


RANKING_KEPT = 5  # the affordance's info keeps this many of the geometric ranking's rows


class RamPerceptionSystem(LeafSystem):
    """RAM's affordance for `instruction`, seen through one camera, in the world frame.

    .. pydrake_system::

        name: RamPerceptionSystem
        input_ports:
        - rgb_image
        - depth_image
        - label_image
        output_ports:
        - affordance
        - perception_result

    segmenter makes the object mask (ram_drake.perception.segmentation): LabelSegmenter in simulation,
    DepthSegmenter or OpenVocabularySegmenter on a real camera, where prompt names the object (default:
    the one nearest the image centre). intrinsics and X_WC come from the scenario; contact is the kind
    of contact the task needs ("grasp", or "push" to close: ram_drake.messages.contact_for_task_kind).
    perception_result carries the retrieval ranking, the 2D affordance (in the object-centric crop's
    pixels), the 3D affordance (camera frame) and per-stage timings for inspection. The affordance's
    info (JSON-ready) says where it came from: the retrieved record (id, task, object), the best of the
    geometric ranking (id, IMD, IoU, cost), the crop (u0, v0, box width and height, crop width and
    height), the 2D affordance in the full image's pixels (contact, direction, transferred waypoints
    and their RANSAC inliers), the 3D one in the camera frame and the stage timings.
    """

    def __init__(
        self,
        perception: RamPerception,
        instruction: str,
        intrinsics: CameraIntrinsics,
        X_WC: np.ndarray,
        segmenter: ObjectSegmenter,
        prompt: SegmentationPrompt | None = None,
        contact: str = "grasp",
    ):
        super().__init__()
        self._contact = contact
        self._perception = perception
        self._instruction = instruction
        self._intrinsics = intrinsics
        self._X_WC = np.asarray(X_WC, dtype=float)
        self._segmenter = segmenter
        self._prompt = prompt or SegmentationPrompt()
        width, height = intrinsics.width, intrinsics.height
        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._label = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(width, height))
        )
        self._result = self.DeclareCacheEntry(
            "RAM perception of the current images",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._CalcResult),
            {self._rgb.ticket(), self._depth.ticket(), self._label.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "perception_result",
            lambda: AbstractValue.Make(object()),
            lambda context, value: value.set_value(self._result.Eval(context)[1]),
            {self._result.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "affordance",
            lambda: AbstractValue.Make(WorldAffordance(np.zeros(3), np.array([1.0, 0.0, 0.0]))),
            self._CalcAffordance,
            {self._result.ticket()},
        )

    def _CalcResult(self, context: Context, value: AbstractValue) -> None:
        rgb = np.asarray(self._rgb.Eval(context).data)[:, :, :3].copy()
        depth = np.asarray(self._depth.Eval(context).data, dtype=np.float32)[:, :, 0].copy()
        label = np.asarray(self._label.Eval(context).data)[:, :, 0]
        frame = RgbdFrame(rgb, depth, self._intrinsics, label)
        mask = self._segmenter.segment(frame, self._prompt).mask
        # RAM compares object-centric images: it perceives in a crop around the object.
        value.set_value(
            perceive_object_centric(
                self._perception,
                rgb,
                depth,
                self._intrinsics,
                self._instruction,
                mask,
                self._X_WC,
                self._contact,
            )
        )

    def _CalcAffordance(self, context: Context, value: AbstractValue) -> None:
        crop, result = self._result.Eval(context)
        lifted = result.affordance_3d
        p_WC = transform_points(self._X_WC, lifted.contact_C)
        direction_W = self._X_WC[:3, :3] @ lifted.direction_C
        record = result.record  # the record whose affordance was transferred (None: no memory used)
        ranking = [] if result.retrieval is None else result.retrieval.geometric[:RANKING_KEPT]
        info = {
            "retrieved_record": None if record is None else record.record_id,
            "retrieved_task": None if record is None else record.task,
            "retrieved_object": None if record is None else record.object_name,
            "ranking": [list(row) for row in ranking],
            "crop": [crop.u0, crop.v0, crop.box_width, crop.box_height, crop.width, crop.height],
            "contact_2d": crop.from_crop(result.affordance_2d.contact_uv).tolist(),
            "direction_2d": _unit(result.affordance_2d.direction_uv / np.array(crop.scale)).tolist(),
            "waypoints_2d": crop.from_crop(result.affordance_2d.waypoints_uv).tolist(),
            "inliers_2d": result.affordance_2d.inliers.tolist(),
            "contact_3d_camera": lifted.contact_C.tolist(),
            "direction_3d_camera": lifted.direction_C.tolist(),
            "stage_ms": dict(result.stage_ms),
        }
        value.set_value(WorldAffordance(p_WC, direction_W, info, contact=self._contact))


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)
