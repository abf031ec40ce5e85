"""Object segmenters: the depth segmenter on ray-cast scenes with exact masks and on a real RealSense
frame (GraspNet), the open-vocabulary slot, the simulation's LabelSegmenter, `ram-drake transfer`
without --mask."""

import json

import numpy as np
import pytest
import scipy.io
from PIL import Image

from ram_drake import cli
from ram_drake.geometry import CameraIntrinsics, depth_to_point_cloud, invert_pose, transform_points
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import WeightsNotFoundError
from ram_drake.perception.segmentation import (
    DepthSegmenter,
    LabelSegmenter,
    OpenVocabularySegmenter,
    RgbdFrame,
    SegmentationError,
    SegmentationPrompt,
    make_segmenter,
)
from ram_drake.perception.synthetic import build_synthetic_memory
from tests.doubles.perception import default_backend

WIDTH, HEIGHT = 320, 240
INTRINSICS = CameraIntrinsics.from_fov(WIDTH, HEIGHT, np.deg2rad(55.0))
# Boxes (centre, half sizes) in the world W, table top at z = 0: a box alone at the origin, and a tall box
# standing on a wide platform, which it meets in a concave crease (no depth jump along the crease).
SCENE = {
    "table": (np.array([0.0, 0.0, -0.5]), np.array([2.0, 2.0, 0.5])),
    "box": (np.array([0.0, 0.0, 0.05]), np.array([0.04, 0.04, 0.05])),
    "platform": (np.array([0.22, 0.02, 0.02]), np.array([0.09, 0.09, 0.02])),
    "tower": (np.array([0.22, 0.02, 0.1]), np.array([0.03, 0.03, 0.06])),
}


def camera_pose(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """X_WC of a camera at eye looking at target, image v pointing down toward world -z."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    X_WC[:3, 3] = eye
    return X_WC


X_WC = camera_pose(np.array([0.05, -0.55, 0.55]), np.array([0.05, 0.0, 0.0]))


def ray_cast(intrinsics: CameraIntrinsics, X_WC: np.ndarray, noise_m: float = 0.001):
    """Depth (metres along the optical axis, with noise) and the name of the box each pixel sees."""
    v, u = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width]
    rays_C = np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones(u.shape)], -1
    )
    rays_W = rays_C @ X_WC[:3, :3].T  # z_C = 1 along each ray: the ray parameter is the depth
    depth = np.full(u.shape, np.inf)
    names = np.full(u.shape, "", dtype=object)
    for name, (centre, half) in SCENE.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (centre - half - X_WC[:3, 3]) / rays_W
            t1 = (centre + half - X_WC[:3, 3]) / rays_W
        near = np.minimum(t0, t1).max(axis=-1)
        far = np.maximum(t0, t1).min(axis=-1)
        hit = (near <= far) & (near > 0) & (near < depth)
        depth[hit], names[hit] = near[hit], name
    noise = np.random.default_rng(0).normal(0.0, noise_m, depth.shape)
    return (depth + noise).astype(np.float32), names


@pytest.fixture(scope="module")
def scene():
    depth, names = ray_cast(INTRINSICS, X_WC)
    rgb = np.full((HEIGHT, WIDTH, 3), 128, np.uint8)
    return RgbdFrame(rgb, depth, INTRINSICS), names


def pixel_of(point_W) -> tuple[float, float]:
    p_C = transform_points(invert_pose(X_WC), np.asarray(point_W, dtype=float))
    return (INTRINSICS.fx * p_C[0] / p_C[2] + INTRINSICS.cx, INTRINSICS.fy * p_C[1] / p_C[2] + INTRINSICS.cy)


def iou(mask: np.ndarray, truth: np.ndarray) -> float:
    return np.count_nonzero(mask & truth) / np.count_nonzero(mask | truth)


def test_a_click_picks_the_object_under_it_and_a_concave_crease_separates_stacked_objects(scene):
    frame, names = scene
    segmenter = DepthSegmenter()
    # Measured IoU 0.95, 0.93, 0.85: each mask misses the rows within min_height_m of what it stands on.
    for name, point_W, least_iou in (
        ("box", [0.0, 0.0, 0.1], 0.9),  # top face
        ("tower", [0.22, -0.01, 0.12], 0.9),  # the face toward the camera
        ("platform", [0.16, -0.05, 0.04], 0.8),  # the platform's top, in front of the tower
    ):
        segmentation = segmenter.segment(frame, SegmentationPrompt(point_uv=pixel_of(point_W)))
        assert segmentation.segmenter == "depth" and segmentation.details["chosen_by"] == "point"
        assert iou(segmentation.mask, names == name) > least_iou, name
    # The support plane is the table: its normal is world +z seen from the camera.
    normal_W = X_WC[:3, :3] @ np.array(segmentation.details["support_plane_normal_C"])
    assert normal_W[2] > 0.999


def test_without_a_prompt_the_object_nearest_the_image_centre_is_taken(scene):
    frame, names = scene
    segmentation = DepthSegmenter().segment(frame)
    assert segmentation.details["chosen_by"] == "image_centre"
    assert iou(segmentation.mask, names == "box") > 0.85


def test_a_box_takes_the_cluster_filling_it_clipped_to_the_box(scene):
    frame, names = scene
    u, v = np.nonzero((names == "tower").T)
    box = (u.min() - 3, v.min() - 3, u.max() + 3, (v.min() + v.max()) / 2)  # the tower's upper half
    mask = DepthSegmenter().segment(frame, SegmentationPrompt(box_uv=box)).mask
    rows = np.nonzero(mask.any(axis=1))[0]
    assert (
        rows.max() <= box[3] and iou(mask, (names == "tower") & (np.arange(HEIGHT) <= box[3])[:, None]) > 0.8
    )


def test_holes_in_the_object_depth_are_filled_and_a_click_on_one_still_finds_it(scene):
    frame, names = scene
    depth = frame.depth.copy()
    u, v = (int(round(value)) for value in pixel_of([0.0, -0.04, 0.05]))  # the front face's centre
    depth[v - 2 : v + 3, u - 2 : u + 3] = 0.0  # a hole, as dark or shiny surfaces leave in real depth
    holed = RgbdFrame(frame.rgb, depth, INTRINSICS)
    mask = DepthSegmenter().segment(holed, SegmentationPrompt(point_uv=(u, v))).mask
    assert mask[v, u] and iou(mask, names == "box") > 0.9


def test_prompts_that_name_nothing_are_typed_errors(scene):
    frame, _ = scene
    segmenter = DepthSegmenter()
    with pytest.raises(SegmentationError, match="no object within 20 px of the clicked pixel"):
        segmenter.segment(frame, SegmentationPrompt(point_uv=pixel_of([-0.3, 0.2, 0.0])))  # bare table
    with pytest.raises(SegmentationError, match="inside the box"):
        segmenter.segment(frame, SegmentationPrompt(box_uv=(0, 0, 10, 10)))
    with pytest.raises(SegmentationError, match="not both"):
        SegmentationPrompt(point_uv=(1, 2), box_uv=(0, 0, 5, 5))
    with pytest.raises(SegmentationError, match="needs a depth image and the camera intrinsics"):
        segmenter.segment(RgbdFrame(frame.rgb), SegmentationPrompt())
    with pytest.raises(SegmentationError, match="depth image is"):
        RgbdFrame(frame.rgb, frame.depth[:10])
    with pytest.raises(
        SegmentationError, match=r"segmenter 'depth' options: unknown field\(s\) \['min_height'\]"
    ):
        make_segmenter("depth", min_height=0.01)
    with pytest.raises(SegmentationError, match="choose one of depth, open_vocabulary"):
        make_segmenter("sam")


def test_the_open_vocabulary_slot_cuts_the_detected_box_out_of_depth(scene):
    frame, names = scene
    u, v = np.nonzero((names == "tower").T)
    asked = []

    def detector(rgb, object_name):
        asked.append(object_name)
        return [((u.min() - 2.0, v.min() - 2.0, u.max() + 2.0, v.max() + 2.0), 0.9)]

    segmenter = OpenVocabularySegmenter(detector=detector)
    segmentation = segmenter.segment(frame, SegmentationPrompt(object_name="bottle"))
    assert asked == ["bottle"] and segmentation.segmenter == "open_vocabulary"
    assert segmentation.details["detection_score"] == 0.9 and iou(segmentation.mask, names == "tower") > 0.85
    nothing = OpenVocabularySegmenter(detector=lambda rgb, name: [])
    with pytest.raises(SegmentationError, match="found no 'mug'"):
        nothing.segment(frame, SegmentationPrompt(object_name="mug"))


def test_the_open_vocabulary_segmenter_without_weights_says_what_to_download(tmp_path):
    with pytest.raises(WeightsNotFoundError, match="model_dir=DIR"):
        make_segmenter("open_vocabulary")
    with pytest.raises(WeightsNotFoundError, match="no zero-shot object detector at"):
        make_segmenter("open_vocabulary", model_dir=str(tmp_path))


def test_the_label_segmenter_fits_the_same_interface():
    label = np.zeros((4, 5), np.int16)
    label[1:3, 2:4] = 7
    label[0, 0] = 9
    frame = RgbdFrame(np.zeros((4, 5, 3), np.uint8), label=label)
    segmentation = LabelSegmenter([7, 9]).segment(frame, SegmentationPrompt())
    assert segmentation.segmenter == "label" and segmentation.mask.sum() == 5
    with pytest.raises(SegmentationError, match="no pixel carries"):
        LabelSegmenter([3]).segment(frame, SegmentationPrompt())
    with pytest.raises(SegmentationError, match="render label image"):
        LabelSegmenter([7]).segment(RgbdFrame(frame.rgb), SegmentationPrompt())


# The real frame: GraspNet-1Billion's example scene (RealSense, 1280x720) with its objects' poses.
GRASPNET_K = (631.549, 631.208, 638.435, 366.499)
# Objects of the scene (index in meta.mat's poses): the cracker box standing on the robot's base plate,
# the tomato soup can lying against the drill, the banana (3 cm thin), the bottle beside the cup.
# Of all 9 objects 6 pass covers_only; the drill splits into body and handle at their concave fold,
# the cup's centre pixel sees its hollow inside at table height, and most of the 2 cm tall nozzle
# lies within min_height_m of the table.
GRASPNET_OBJECTS = {"cracker box": 0, "soup can": 1, "banana": 2, "bottle": 8}


@pytest.fixture(scope="module")
def graspnet(real_rgbd_dir):
    folder = real_rgbd_dir / "graspnet-tabletop"
    rgb = np.asarray(Image.open(folder / "color.png").convert("RGB"))
    depth = np.asarray(Image.open(folder / "depth.png")).astype(np.float32) / 1000.0
    intrinsics = CameraIntrinsics(rgb.shape[1], rgb.shape[0], *GRASPNET_K)
    centres_C = scipy.io.loadmat(folder / "meta.mat")["poses"][:, 3, :].T  # (9, 3) object origins
    pixels = np.array([[intrinsics.fx * x / z + intrinsics.cx, intrinsics.fy * y / z + intrinsics.cy]
                       for x, y, z in centres_C])  # fmt: skip
    return folder, RgbdFrame(rgb, depth, intrinsics), centres_C, pixels


def covers_only(mask: np.ndarray, index: int, frame: RgbdFrame, centres_C: np.ndarray, pixels: np.ndarray):
    """The mask holds object `index`'s centre pixel, no other object's, and only points near its centre."""
    holds = [mask[int(round(v)), int(round(u))] for u, v in pixels]
    cloud, _ = depth_to_point_cloud(frame.intrinsics, frame.depth, mask)
    # 0.15 m: the half-diagonal of the largest object (the cracker box, 21 x 16 x 7 cm).
    near = np.linalg.norm(cloud - centres_C[index], axis=1) < 0.15
    return holds[index] and sum(holds) == 1 and near.mean() > 0.99


def test_a_click_on_a_real_frame_segments_the_object_under_it(graspnet):
    _, frame, centres_C, pixels = graspnet
    segmenter = DepthSegmenter()
    for name, index in GRASPNET_OBJECTS.items():
        mask = segmenter.segment(frame, SegmentationPrompt(point_uv=tuple(pixels[index]))).mask
        assert covers_only(mask, index, frame, centres_C, pixels), name
        assert mask.sum() > 4000, name  # more than the pixels around the click (objects: 7000-40000 px)


@pytest.fixture(scope="module")
def memory_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("segmentation") / "memory"
    build_synthetic_memory(MemoryStore.open(path, create=True), 3, 160, 120, seed=5)
    return path


def test_transfer_without_a_mask_segments_the_clicked_object_and_puts_the_contact_on_it(
    graspnet, memory_path, tmp_path, monkeypatch
):
    import ram_drake.perception.features as features

    backend = default_backend()
    monkeypatch.setattr(features, "make_backend", lambda name, **options: backend)
    folder, frame, centres_C, pixels = graspnet
    bottle = GRASPNET_OBJECTS["bottle"]
    u, v = pixels[bottle]
    status = cli.main(
        ["transfer", "--rgb", str(folder / "color.png"), "--depth", str(folder / "depth.png"),
         "--intrinsics", ",".join(map(str, GRASPNET_K)), "--instruction", "open the drawer",
         "--memory", str(memory_path), "--click", f"{u:.0f},{v:.0f}", "--out", str(tmp_path)]
    )  # fmt: skip
    assert status == 0
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["segmenter"] == "depth" and result["segmentation"]["chosen_by"] == "point"
    mask = np.asarray(Image.open(tmp_path / "mask.png")) > 0
    assert covers_only(mask, bottle, frame, centres_C, pixels)
    contact_u, contact_v = np.round(result["contact_2d"]).astype(int)
    assert mask[contact_v, contact_u]
    assert (
        np.linalg.norm(np.array(result["contact_3d"]) - centres_C[bottle]) < 0.1
    )  # the bottle is 17 cm tall


def test_transfer_segmentation_arguments_are_checked(graspnet, memory_path, tmp_path, capsys):
    folder, *_ = graspnet
    base = ["transfer", "--rgb", str(folder / "color.png"), "--instruction", "open the drawer",
            "--memory", str(memory_path), "--out", str(tmp_path)]  # fmt: skip
    depth = ["--depth", str(folder / "depth.png"), "--intrinsics", ",".join(map(str, GRASPNET_K))]
    assert cli.main([*base, "--click", "600,400"]) == 2
    assert "give --depth, not --mask" in capsys.readouterr().err
    assert cli.main([*base, *depth, "--click", "600"]) == 2
    assert "--click must be 2 comma-separated pixel coordinates u,v" in capsys.readouterr().err
    assert cli.main([*base, *depth, "--click", "20,700"]) == 2  # the bare table mat, bottom left
    assert "no object within" in capsys.readouterr().err
