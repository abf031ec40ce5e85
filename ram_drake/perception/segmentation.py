"""Object segmenters: which pixels of a camera image belong to the object RAM should act on.

One interface (ObjectSegmenter.segment(frame, prompt) -> Segmentation) behind three kinds:
- LabelSegmenter: simulation's exact masks from the render label image (the target's labels);
- DepthSegmenter: the weights-free default for real RGB-D. It fits the support plane by RANSAC on the
  depth cloud, keeps what stands above it, cuts that into clusters at depth jumps and concave creases
  (where two objects, or an object and what it stands on, meet) and picks the cluster the prompt names:
  the one under a clicked pixel, the one filling a box (clipped to the box), or the one nearest the
  image centre;
- OpenVocabularySegmenter: a zero-shot detector (OWL-ViT, OWLv2, Grounding DINO through transformers,
  from local weights only) finds the prompt's object name as a box; DepthSegmenter cuts the mask out
  of that box.
make_segmenter(name, **options) builds one by name (SEGMENTER_NAMES). Pixels are (u, v): u right,
v down; 3D quantities are in the camera frame C (x right, y down, z forward; metres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy import ndimage

from ram_drake.fields import check_fields
from ram_drake.geometry import CameraIntrinsics, valid_depth_mask
from ram_drake.perception.errors import PerceptionError, WeightsNotFoundError


class SegmentationError(PerceptionError):
    """No object mask could be made: the frame lacks what the segmenter needs or the prompt names nothing."""


@dataclass(frozen=True)
class RgbdFrame:
    """One camera view; depth in float metres (0, NaN, inf invalid), label: simulation's render labels."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None
    label: np.ndarray | None = None  # (H, W) int

    def __post_init__(self) -> None:
        height, width = np.shape(self.rgb)[:2]
        for name in ("depth", "label"):
            image = getattr(self, name)
            if image is not None and np.shape(image) != (height, width):
                raise SegmentationError(
                    f"{name} image is {np.shape(image)} but the rgb image is {(height, width)}"
                )
        if self.intrinsics is not None and (self.intrinsics.width, self.intrinsics.height) != (width, height):
            raise SegmentationError(
                f"intrinsics describe a {self.intrinsics.width}x{self.intrinsics.height} image but the rgb "
                f"image is {width}x{height}"
            )


@dataclass(frozen=True)
class SegmentationPrompt:
    """What names the object; with none of these the segmenter takes the object nearest the image centre.

    point_uv: a clicked pixel (u, v). box_uv: (u_min, v_min, u_max, v_max), inclusive pixel
    coordinates. object_name: a noun for open-vocabulary segmenters ("drawer").
    """

    point_uv: tuple[float, float] | None = None
    box_uv: tuple[float, float, float, float] | None = None
    object_name: str | None = None

    def __post_init__(self) -> None:
        if self.point_uv is not None and self.box_uv is not None:
            raise SegmentationError("name the object by a point or by a box, not both")
        if self.box_uv is not None:
            u_min, v_min, u_max, v_max = self.box_uv
            if not (u_min <= u_max and v_min <= v_max):
                raise SegmentationError(
                    f"box {self.box_uv} must read u_min,v_min,u_max,v_max with min <= max"
                )


@dataclass(frozen=True)
class Segmentation:
    """An object mask, the segmenter that made it (its name, for result files) and how it chose."""

    mask: np.ndarray  # (H, W) bool, not empty
    segmenter: str
    details: dict[str, Any] = field(default_factory=dict)  # JSON-ready


class ObjectSegmenter(Protocol):
    """Anything that turns a camera frame and a prompt into an object mask."""

    name: str

    def segment(self, frame: RgbdFrame, prompt: SegmentationPrompt) -> Segmentation: ...


class LabelSegmenter:
    """Simulation's stand-in for a real segmenter: the pixels of the given render labels (exact masks).

    It ignores the prompt: the episode already knows its target's labels.
    """

    name = "label"

    def __init__(self, labels: list[int]):
        if not labels:
            raise SegmentationError("LabelSegmenter needs at least one render label")
        self.labels = np.asarray(sorted(labels))

    def segment(self, frame: RgbdFrame, prompt: SegmentationPrompt = SegmentationPrompt()) -> Segmentation:
        if frame.label is None:
            raise SegmentationError("LabelSegmenter needs the render label image (simulation only)")
        mask = np.isin(frame.label, self.labels)
        if not mask.any():
            raise SegmentationError(f"no pixel carries the target's render labels {self.labels.tolist()}")
        return Segmentation(mask, self.name, {"labels": self.labels.tolist()})


@dataclass(frozen=True)
class DepthSegmenterConfig:
    """Settings of DepthSegmenter. Pixel quantities are in pixels of the processed (downsampled) image."""

    max_pixels: int = 640 * 480  # larger images are processed on every n-th pixel (n = 2 for 1280x720)
    plane_threshold_m: float = 0.01  # RANSAC inlier band around the support plane
    plane_iterations: int = 200
    plane_sample_points: int = 20000  # RANSAC scores planes on this many random valid points
    min_height_m: float = 0.007  # object points stand at least this far above the plane (real noise ~4 mm)
    depth_jump_fraction: float = 0.02  # neighbours farther apart than this x depth are a depth jump
    normal_window_px: int = 5  # depth smoothing window for the normals
    normal_span_px: int = 2  # normals from the cloud's differences over +-span pixels
    crease_angle_deg: float = 30.0  # a concave fold sharper than this separates clusters
    crease_step_px: int = 2  # normals compared this many pixels apart (beyond the smoothing's blur)
    edge_dilation_px: int = 2  # widen jumps and creases so a one-pixel bridge cannot join two objects
    min_cluster_fraction: float = 0.0005  # smaller clusters (fraction of the processed image) are noise
    prompt_radius_px: float = 20.0  # a click or the image centre off every cluster takes one this near (px)
    seed: int = 0  # RANSAC sampling


@dataclass(frozen=True)
class SupportPlane:
    """n . p + offset = 0 in the camera frame, n a unit normal pointing to the camera's side (offset > 0)."""

    normal_C: np.ndarray
    offset_m: float
    inlier_fraction: float

    def height(self, cloud_C: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) from the plane, positive on the camera's side."""
        return cloud_C @ self.normal_C + self.offset_m


def organised_cloud(intrinsics: CameraIntrinsics, depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame points of every pixel (garbage where depth is invalid)."""
    height, width = depth.shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    z = np.where(valid_depth_mask(depth), depth, 0.0).astype(np.float32)
    return np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], -1)


def fit_support_plane(
    cloud_C: np.ndarray, config: DepthSegmenterConfig = DepthSegmenterConfig()
) -> SupportPlane:
    """The plane holding the most of the (N, 3) points within config.plane_threshold_m (RANSAC), refined by
    least squares on its inliers."""
    if len(cloud_C) < 3:
        raise SegmentationError(
            f"the depth image has {len(cloud_C)} valid pixels; a support plane needs more"
        )
    rng = np.random.default_rng(config.seed)
    sample = cloud_C[rng.choice(len(cloud_C), min(len(cloud_C), config.plane_sample_points), replace=False)]
    best_count, best_normal, best_offset = 0, None, 0.0
    for _ in range(config.plane_iterations):
        a, b, c = sample[rng.choice(len(sample), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < 1e-12:
            continue
        normal /= norm
        offset = -normal @ a
        count = int(np.count_nonzero(np.abs(sample @ normal + offset) < config.plane_threshold_m))
        if count > best_count:
            best_count, best_normal, best_offset = count, normal, offset
    if best_normal is None or best_count < 3:
        raise SegmentationError("no support plane found in the depth image (degenerate depth)")
    inliers = sample[np.abs(sample @ best_normal + best_offset) < config.plane_threshold_m]
    centre = inliers.mean(axis=0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
    offset = -normal @ centre
    if offset < 0:  # the camera (origin) lies on the positive side
        normal, offset = -normal, -offset
    return SupportPlane(normal, float(offset), best_count / len(sample))


def surface_normals(
    intrinsics: CameraIntrinsics, depth: np.ndarray, config: DepthSegmenterConfig
) -> np.ndarray:
    """(H, W, 3) unit normals, oriented toward the camera, of the depth image smoothed over its valid
    pixels (which also bridges holes narrower than the smoothing window)."""
    valid = valid_depth_mask(depth)
    window = config.normal_window_px
    weight = ndimage.uniform_filter(valid.astype(np.float32), window)
    smooth = ndimage.uniform_filter(np.where(valid, depth, 0.0), window) / np.maximum(weight, 1e-6)
    points = organised_cloud(intrinsics, np.where(weight > 0, smooth, 0.0))
    k = config.normal_span_px
    along_u = np.zeros_like(points)
    along_v = np.zeros_like(points)
    along_u[:, k:-k] = points[:, 2 * k :] - points[:, : -2 * k]
    along_v[k:-k] = points[2 * k :] - points[: -2 * k]
    normals = np.cross(along_u, along_v)
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    normals[(normals * points).sum(axis=-1) > 0] *= -1.0
    return normals


def cluster_edges(
    cloud_C: np.ndarray, valid: np.ndarray, normals: np.ndarray, config: DepthSegmenterConfig
) -> np.ndarray:
    """(H, W) bool: pixels beside a depth jump, a concave crease or a region without depth (sensors lose
    depth in the shadow beside an occluding edge; holes inside an object are filled in its mask)."""
    edges = np.zeros(cloud_C.shape[:2], dtype=bool)
    cos_crease = np.cos(np.radians(config.crease_angle_deg))
    for axis in (0, 1):
        for step, test in ((1, "jump"), (config.crease_step_px, "crease")):
            first = [slice(None), slice(None)]
            second = [slice(None), slice(None)]
            first[axis], second[axis] = slice(0, -step), slice(step, None)
            p, q = cloud_C[tuple(first)], cloud_C[tuple(second)]
            n_p, n_q = normals[tuple(first)], normals[tuple(second)]
            if test == "jump":
                # A jump leaves both points' tangent planes (a steep but smooth face stays near them).
                limit = config.depth_jump_fraction * np.minimum(p[..., 2], q[..., 2])
                edge = (np.abs(((q - p) * n_p).sum(axis=-1)) > limit) | (
                    np.abs(((q - p) * n_q).sum(axis=-1)) > limit
                )
            else:
                # Convex folds turn the normals apart along the step, concave ones toward each other.
                edge = (((q - p) * (n_q - n_p)).sum(axis=-1) < 0) & ((n_p * n_q).sum(axis=-1) < cos_crease)
            both_valid = valid[tuple(first)] & valid[tuple(second)]
            edge = (edge & both_valid) | (valid[tuple(first)] != valid[tuple(second)])
            edges[tuple(first)] |= edge
            edges[tuple(second)] |= edge
    return edges


class DepthSegmenter:
    """The weights-free segmenter for real RGB-D (see the module docstring); needs depth and intrinsics."""

    name = "depth"

    def __init__(self, config: DepthSegmenterConfig | None = None):
        self.config = config or DepthSegmenterConfig()

    def segment(self, frame: RgbdFrame, prompt: SegmentationPrompt = SegmentationPrompt()) -> Segmentation:
        if frame.depth is None or frame.intrinsics is None:
            raise SegmentationError(
                "the depth segmenter needs a depth image and the camera intrinsics (--depth, --intrinsics)"
            )
        config = self.config
        depth = np.asarray(frame.depth, dtype=np.float32)
        height, width = depth.shape
        stride = max(1, int(np.ceil(np.sqrt(height * width / config.max_pixels))))
        intrinsics = frame.intrinsics
        coarse_intrinsics = CameraIntrinsics(
            len(range(0, width, stride)),
            len(range(0, height, stride)),
            intrinsics.fx / stride,
            intrinsics.fy / stride,
            intrinsics.cx / stride,
            intrinsics.cy / stride,
        )
        coarse_depth = depth[::stride, ::stride]
        valid = valid_depth_mask(coarse_depth)
        cloud = organised_cloud(coarse_intrinsics, coarse_depth)
        plane = fit_support_plane(cloud[valid], config)
        above = valid & (plane.height(cloud) > config.min_height_m)
        edges = ndimage.binary_dilation(
            cluster_edges(cloud, valid, surface_normals(coarse_intrinsics, coarse_depth, config), config),
            iterations=config.edge_dilation_px,
        )
        labels, count = ndimage.label(above & ~edges)
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        sizes[0] = 0
        labels[sizes[labels] < config.min_cluster_fraction * labels.size] = 0
        # Give the pixels beside edges back to the nearest cluster (the edges were widened).
        nearest = ndimage.distance_transform_edt(labels == 0, return_distances=True, return_indices=True)
        reach = nearest[0] <= config.edge_dilation_px + 1
        grown = np.where(above & reach, labels[nearest[1][0], nearest[1][1]], 0)
        grown[labels > 0] = labels[labels > 0]
        if not grown.any():
            raise SegmentationError(
                "nothing stands above the support plane: is the object in view and the depth registered?"
            )
        chosen, how = self._choose(grown, prompt, stride)
        # Back to full resolution: keep the full image's pixels above the plane or without depth, fill holes.
        mask = np.repeat(np.repeat(grown == chosen, stride, axis=0), stride, axis=1)[:height, :width]
        full_valid = valid_depth_mask(depth)
        full_above = plane.height(organised_cloud(intrinsics, depth)) > config.min_height_m
        mask &= full_above | ~full_valid
        if prompt.box_uv is not None:
            mask &= box_pixels(prompt.box_uv, (height, width))
        mask = ndimage.binary_fill_holes(mask)
        if not mask.any():
            raise SegmentationError("the chosen cluster left no pixel at full resolution")
        details = {
            "chosen_by": how,
            "clusters": int(len(np.unique(grown)) - 1),
            "mask_pixels": int(mask.sum()),
            "support_plane_normal_C": plane.normal_C.tolist(),
            "support_plane_offset_m": plane.offset_m,
            "support_plane_inlier_fraction": plane.inlier_fraction,
            "processed_stride": stride,
        }
        return Segmentation(mask, self.name, details)

    def _choose(self, labels: np.ndarray, prompt: SegmentationPrompt, stride: int) -> tuple[int, str]:
        """The cluster id the prompt names and how it was chosen."""
        height, width = labels.shape
        if prompt.box_uv is not None:
            u_min, v_min, u_max, v_max = (value / stride for value in prompt.box_uv)
            inside = labels[
                max(0, int(np.ceil(v_min))) : int(np.floor(v_max)) + 1,
                max(0, int(np.ceil(u_min))) : int(np.floor(u_max)) + 1,
            ]
            counts = np.bincount(inside.ravel(), minlength=labels.max() + 1)
            counts[0] = 0
            if not counts.any():
                raise SegmentationError(
                    f"no object stands above the support plane inside the box {prompt.box_uv}"
                )
            return int(np.argmax(counts)), "box"
        if prompt.point_uv is not None:
            target, what, how = np.asarray(prompt.point_uv, dtype=float), "the clicked pixel", "point"
        else:
            target, what, how = (
                np.array([(width * stride - 1) / 2, (height * stride - 1) / 2]),
                "the image centre",
                "image_centre",
            )
        v, u = np.nonzero(labels)
        distances = np.hypot(u * stride - target[0], v * stride - target[1])
        closest = int(np.argmin(distances))
        if distances[closest] > self.config.prompt_radius_px * stride:
            raise SegmentationError(
                f"no object within {self.config.prompt_radius_px * stride:g} px of {what} "
                f"{tuple(target.tolist())} (it lies on the support plane or has no depth): click on the "
                "object or give a box"
            )
        return int(labels[v[closest], u[closest]]), how


def box_pixels(box_uv: tuple[float, float, float, float], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixels of an inclusive (u_min, v_min, u_max, v_max) box."""
    height, width = shape
    v, u = np.mgrid[0:height, 0:width]
    u_min, v_min, u_max, v_max = box_uv
    return (u >= u_min) & (u <= u_max) & (v >= v_min) & (v <= v_max)


# rgb (H, W, 3) uint8 and an object name -> [(box (u_min, v_min, u_max, v_max), score)], best first
Detector = Callable[[np.ndarray, str], list[tuple[tuple[float, float, float, float], float]]]


class OpenVocabularySegmenter:
    """An open-vocabulary detector's best box for the prompt's object name, cut out by DepthSegmenter.

    detector: a Detector, or None to load a transformers zero-shot object detector (OWL-ViT, OWLv2,
    Grounding DINO) from model_dir, local files only. A prompt with a point or a box skips the detector.
    """

    name = "open_vocabulary"

    def __init__(
        self,
        model_dir: str | None = None,
        detector: Detector | None = None,
        score_threshold: float = 0.1,
        depth: DepthSegmenter | None = None,
    ):
        if detector is None:
            if model_dir is None:
                raise WeightsNotFoundError(
                    "the open_vocabulary segmenter needs a zero-shot detector's weights: download one "
                    "once (e.g. `huggingface-cli download google/owlv2-base-patch16-ensemble --local-dir "
                    "DIR`) and pass model_dir=DIR"
                )
            detector = load_zero_shot_detector(model_dir, score_threshold)
        self.detector = detector
        self.model_dir = model_dir
        self.depth = depth or DepthSegmenter()

    def segment(self, frame: RgbdFrame, prompt: SegmentationPrompt = SegmentationPrompt()) -> Segmentation:
        details: dict[str, Any] = {}
        if prompt.point_uv is None and prompt.box_uv is None:
            if not prompt.object_name:
                raise SegmentationError(
                    "the open_vocabulary segmenter needs an object name, a point or a box"
                )
            detections = self.detector(frame.rgb, prompt.object_name)
            if not detections:
                raise SegmentationError(f"the detector found no {prompt.object_name!r} in the image")
            box, score = detections[0]
            details = {"detected_box_uv": [float(value) for value in box], "detection_score": float(score)}
            prompt = SegmentationPrompt(box_uv=tuple(float(value) for value in box))
        cut = self.depth.segment(frame, prompt)
        details.update(cut.details, model_dir=self.model_dir)
        return Segmentation(cut.mask, self.name, details)


def load_zero_shot_detector(model_dir: str, score_threshold: float = 0.1) -> Detector:
    """A Detector over a transformers zero-shot object detection model saved in model_dir."""
    if not (Path(model_dir) / "config.json").is_file():
        raise WeightsNotFoundError(
            f"no zero-shot object detector at {model_dir!r} (no config.json): save one there with "
            "save_pretrained, e.g. google/owlv2-base-patch16-ensemble"
        )
    import torch
    from transformers import AutoModelForZeroShotObjectDetection, AutoProcessor

    try:
        processor = AutoProcessor.from_pretrained(model_dir, local_files_only=True)
        model = AutoModelForZeroShotObjectDetection.from_pretrained(model_dir, local_files_only=True).eval()
    except (OSError, ValueError) as error:
        raise WeightsNotFoundError(
            f"no zero-shot object detector at {model_dir!r} (local files only): save one there with "
            f"save_pretrained, e.g. google/owlv2-base-patch16-ensemble ({error})"
        ) from None

    def detect(rgb: np.ndarray, object_name: str) -> list[tuple[tuple[float, float, float, float], float]]:
        height, width = rgb.shape[:2]
        inputs = processor(text=[[object_name]], images=rgb, return_tensors="pt")
        with torch.inference_mode():
            outputs = model(**inputs)
        result = processor.post_process_object_detection(
            outputs, threshold=score_threshold, target_sizes=[(height, width)]
        )[0]
        order = torch.argsort(result["scores"], descending=True)
        return [(tuple(result["boxes"][i].tolist()), float(result["scores"][i])) for i in order]

    return detect


SEGMENTER_NAMES = ("depth", "open_vocabulary")


def make_segmenter(name: str = "depth", **options: Any) -> ObjectSegmenter:
    """A real-image segmenter by name: depth (DepthSegmenterConfig fields as options) or open_vocabulary
    (model_dir=DIR, score_threshold=...)."""
    if name == "depth":
        check_fields(
            options,
            (),
            DepthSegmenterConfig.__dataclass_fields__,
            "segmenter 'depth' options",
            SegmentationError,
        )
        return DepthSegmenter(DepthSegmenterConfig(**options))
    if name == "open_vocabulary":
        check_fields(
            options,
            (),
            ("model_dir", "score_threshold"),
            "segmenter 'open_vocabulary' options",
            SegmentationError,
        )
        return OpenVocabularySegmenter(**options)
    raise SegmentationError(f"unknown segmenter {name!r}; choose one of {', '.join(SEGMENTER_NAMES)}")
