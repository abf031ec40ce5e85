"""RamPerception end to end, its load/extraction counters, `ram-drake transfer` and `perf perception`."""

import json

import numpy as np
import pytest
from PIL import Image

from ram_drake import cli
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.errors import PerceptionError
from ram_drake.perception.perf import STAGE_NAMES, cpu_description, cpu_line, run_perception_perf
from ram_drake.perception.pipeline import RamPerception
from ram_drake.perception.synthetic import (
    build_synthetic_memory,
    draw_synthetic_object,
    front_normal,
    synthetic_intrinsics,
)
from tests.doubles.perception import default_backend

WIDTH, HEIGHT = 160, 120
INTRINSICS = synthetic_intrinsics(WIDTH, HEIGHT)


@pytest.fixture(scope="session")
def default():
    return default_backend()


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("pipeline") / "memory"
    build_synthetic_memory(MemoryStore.open(path, create=True), 6, WIDTH, HEIGHT, seed=5)
    return path


@pytest.fixture(scope="module")
def perception(store_path, default):
    return RamPerception(MemoryStore.open(store_path), default)


def test_building_the_perception_warms_the_encoder_at_the_object_centric_size(store_path, default):
    """The robot's one query per episode is a process's first: the encoder's first pass (oneDNN's
    primitives, its buffers) is taken when the perception is built, on a blank crop-sized image."""
    store = MemoryStore.open(store_path)
    RamPerception(store, default)  # the memory's features are cached: only the warm-up encodes
    _, extractions = default.load_counts()
    RamPerception(store, default)
    assert default.load_counts()[1] == extractions + 1


def test_a_query_loads_no_model_and_encodes_only_the_target(perception):
    target = draw_synthetic_object("drawer", 1234, WIDTH, HEIGHT)
    loads, extractions = perception.backend.load_counts()
    result = perception(target.image, target.depth(), INTRINSICS, "please open the drawer", target.mask)
    assert perception.backend.load_counts() == (loads, extractions + 1)
    assert result.retrieval.best.task == "open the drawer"
    a2, a3 = result.affordance_2d, result.affordance_3d
    assert target.mask[int(a2.contact_uv[1]), int(a2.contact_uv[0])]  # restricted to the mask
    assert np.isclose(np.linalg.norm(a2.direction_uv), 1.0)
    assert a3 is not None and np.isclose(np.linalg.norm(a3.direction_C), 1.0)
    assert 0.9 < a3.contact_C[2] < 1.2  # on the synthetic front, ~1 m away
    assert set(result.stage_ms) == {"encode", "retrieval", "transfer", "lifting"}


def test_a_target_identical_to_a_record_gets_its_contact_and_pull_direction(perception, store_path):
    store = MemoryStore.open(store_path)
    record = store.records()[2]
    item = draw_synthetic_object("microwave", 5 * 1_000_003 + 2, WIDTH, HEIGHT)  # record 2's drawing
    assert np.array_equal(item.image, store.load_image(record))
    result = perception(item.image, item.depth(), INTRINSICS, "open the microwave", item.mask)
    assert result.retrieval.best.record_id == record.record_id
    a2, a3 = result.affordance_2d, result.affordance_3d
    assert np.linalg.norm(a2.contact_uv - record.contact) < 2.0
    pull_uv = record.waypoints[-1] - record.contact  # ~19 px at this size: 1 px error is 3 deg
    assert a2.direction_uv @ pull_uv / np.linalg.norm(pull_uv) > np.cos(np.deg2rad(10.0))
    # The pull is along the front's normal, which lifting recovers from the depth.
    assert a3.direction_C @ front_normal(item.yaw) > np.cos(np.deg2rad(10.0))


def test_a_query_without_depth_stops_at_2d_and_bad_inputs_are_typed_errors(perception):
    target = draw_synthetic_object("cabinet", 77, WIDTH, HEIGHT)
    result = perception(target.image, None, None, "open the cabinet", target.mask)
    assert result.affordance_3d is None and result.affordance_2d.inlier_count >= 2
    with pytest.raises(PerceptionError, match="empty"):
        perception(target.image, None, None, "open the cabinet", np.zeros((HEIGHT, WIDTH), bool))
    with pytest.raises(PerceptionError, match="intrinsics"):
        perception(target.image, target.depth(), None, "open the cabinet", target.mask)
    with pytest.raises(PerceptionError, match="uint8"):
        perception(target.image.astype(float), None, None, "open the cabinet", target.mask)


def test_a_depth_image_of_another_size_is_a_typed_error(perception):
    target = draw_synthetic_object("drawer", 12, WIDTH, HEIGHT)
    half = target.depth()[::2, ::2]  # 80x60 beside a 160x120 rgb image
    with pytest.raises(PerceptionError, match=r"depth is \(60, 80\) but the rgb image is \(120, 160\)"):
        perception(target.image, half, INTRINSICS, "open the drawer", target.mask)


@pytest.mark.parametrize("view", ["object-centric", "full-frame"])
def test_perf_reports_zero_model_loads_and_one_extraction_per_query(default, view):
    report = run_perception_perf(
        records=4,
        queries=2,
        width=WIDTH,
        height=HEIGHT,
        backend=default,
        view=view,
    )
    assert report["records"] == 4 and report["backend"] == "default" and report["view"] == view
    assert report["model_loads_per_query"] == 0.0
    assert report["feature_extractions_per_query"] == 1.0
    assert set(report["stage_ms"]) == set(STAGE_NAMES) and report["total_ms"] > 0
    assert report["peak_resident_mb"] > 0 and report["retrieval_ms"] > 0 and len(report["retrieved"]) == 2
    per_query = report["retrieval_ms_per_query"]
    assert len(per_query) == 2 and report["retrieval_ms"] == pytest.approx(sum(per_query) / 2)
    assert len(report["total_ms_per_query"]) == 2 and report["cpu"]["cores"] >= 1


CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 26
model\t\t: 2
model name\t: AMD EPYC
flags\t\t: fpu sse avx2 avx512f avx512bw avx512_bf16 hypervisor

processor\t: 1
model name\t: Another CPU
flags\t\t: amx_bf16
"""


def test_perf_names_the_cpu_its_figures_come_from():
    cpu = cpu_description(CPUINFO)
    assert cpu["model_name"] == "AMD EPYC" and (cpu["family"], cpu["model"]) == ("26", "2")
    assert cpu["flags"] == ["avx2", "avx512f", "avx512_bf16"]  # the first processor's, in CPU_FLAGS order
    assert cpu_line(cpu) == f"AMD EPYC (family 26, model 2), {cpu['cores']} cores, avx2 avx512f avx512_bf16"
    assert cpu_line({"cores": 2}) == "2 cores, none of avx2 avx512f avx512_bf16 amx_bf16"


def test_perf_checks_its_answers_against_exact_imd_when_asked(default):
    report = run_perception_perf(
        records=4, queries=2, width=WIDTH, height=HEIGHT, backend=default, check_exact=True
    )
    same = report["exact_imd_agreement"]
    assert same == {"queries": 2, "best_record": 2, "transferred_record": 2, "affordance": 2}
    assert report["model_loads_per_query"] == 0.0 and report["feature_extractions_per_query"] == 1.0


def test_perf_scales_a_memory_beyond_its_images_and_keeps_it_in_memory_dir(default, tmp_path):
    def measure():
        return run_perception_perf(
            records=60,
            queries=2,
            width=WIDTH,
            height=HEIGHT,
            backend=default,
            threads=1,
            memory_dir=tmp_path,
            base_records=6,
        )

    report = measure()
    assert report["records"] == 60 and report["threads"] == 1
    assert report["model_loads_per_query"] == 0.0 and report["feature_extractions_per_query"] == 1.0
    assert report["setup_s"]["index_build"] >= 0 and report["setup_s"]["scaled_embeddings"] > 0
    store = MemoryStore.open(tmp_path / "synthetic-6-160x120-seed0-crops")
    assert len(store) == 6  # 6 images, 60 rows
    # The records are cut as `ram-drake collect` cuts them: the object's crop, 384 px on its longer side.
    assert all(max(store.load_image(record).shape[:2]) == 384 for record in store.records())
    assert len(list(tmp_path.glob("global-60-*.f32"))) == 1
    assert measure()["retrieved"] == report["retrieved"]  # the kept memory, the same answers


@pytest.fixture
def cached_backend(monkeypatch, default):
    """`make_backend("default")` returns the session's backend (no reload inside cli.main)."""
    import ram_drake.perception.features as features

    monkeypatch.setattr(features, "make_backend", lambda name, **options: default)


def test_transfer_command_writes_result_json_and_figure(tmp_path, store_path, cached_backend, capsys):
    target = draw_synthetic_object("microwave", 4321, WIDTH, HEIGHT)
    Image.fromarray(target.image).save(tmp_path / "rgb.png")
    Image.fromarray(target.mask.astype(np.uint8) * 255).save(tmp_path / "mask.png")
    depth_mm = np.round(target.depth() * 1000).astype(np.uint16)
    Image.fromarray(depth_mm).save(tmp_path / "depth.png")
    k = INTRINSICS
    status = cli.main(
        [
            "transfer",
            "--rgb",
            str(tmp_path / "rgb.png"),
            "--depth",
            str(tmp_path / "depth.png"),
            "--intrinsics",
            f"{k.fx},{k.fy},{k.cx},{k.cy}",
            "--instruction",
            "open the microwave",
            "--memory",
            str(store_path),
            "--mask",
            str(tmp_path / "mask.png"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert status == 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["retrieved_task"] == "open the microwave" and len(result["contact_3d"]) == 3
    assert np.isclose(np.linalg.norm(result["direction_2d"]), 1.0)
    with Image.open(tmp_path / "out" / "transfer.png") as figure:
        assert figure.size == (2 * WIDTH, HEIGHT)
    assert result["scores"]["geometric"] and not result["cross_task"]
    status = cli.main(
        [
            "transfer",
            "--rgb",
            str(tmp_path / "rgb.png"),
            "--instruction",
            "open the microwave",
            "--memory",
            str(store_path),
            "--no-geometric-retrieval",
            "--no-task-retrieval",
            "--out",
            str(tmp_path / "ablation"),
        ]
    )
    assert status == 0
    ablation = json.loads((tmp_path / "ablation" / "result.json").read_text())
    assert ablation["scores"]["geometric"] == [] and ablation["contact_3d"] is None
    assert "whole image" in capsys.readouterr().err


def test_transfer_command_errors_are_one_line(tmp_path, store_path, cached_backend, capsys):
    target = draw_synthetic_object("drawer", 5, WIDTH, HEIGHT)
    Image.fromarray(target.image).save(tmp_path / "rgb.png")
    Image.fromarray(np.zeros((HEIGHT, WIDTH), np.uint8)).save(tmp_path / "empty.png")
    np.save(tmp_path / "depth.npy", target.depth())
    base = [
        "transfer",
        "--rgb",
        str(tmp_path / "rgb.png"),
        "--instruction",
        "open the drawer",
        "--memory",
        str(store_path),
        "--out",
        str(tmp_path / "out"),
    ]
    assert cli.main([*base, "--depth", str(tmp_path / "depth.npy"), "--intrinsics", "1,2,3"]) == 2
    assert "fx,fy,cx,cy" in capsys.readouterr().err
    assert cli.main([*base, "--mask", str(tmp_path / "empty.png")]) == 2
    assert f"--mask: mask {tmp_path / 'empty.png'} is empty" in capsys.readouterr().err
    assert cli.main([*base[:-4], "--memory", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    # Files that are not images, and directories, are one-line errors too (not tracebacks).
    (tmp_path / "notes.png").write_text("not an image")
    for flag, path in (
        ("--rgb", tmp_path / "notes.png"),
        ("--rgb", tmp_path),
        ("--mask", tmp_path / "notes.png"),
    ):
        arguments = [*base, flag, str(path)] if flag == "--mask" else [*base[:1], flag, str(path), *base[3:]]
        assert cli.main(arguments) == 2
        error = capsys.readouterr().err
        assert f"{flag}: " in error, error
        assert f"{path} is not an image file" in error or f"{path} is a directory" in error, error
        assert "Traceback" not in error
        assert len(error.strip().splitlines()) == 1


def test_perf_command_prints_one_json_object(cached_backend, capsys):
    status = cli.main(
        [
            "perf",
            "perception",
            "--records",
            "3",
            "--queries",
            "1",
            "--width",
            str(WIDTH),
            "--height",
            str(HEIGHT),
            "--json",
        ]
    )
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["model_loads_per_query"] == 0 and report["feature_extractions_per_query"] == 1


def test_perf_command_without_json_prints_a_summary(cached_backend, capsys):
    arguments = ["perf", "perception", "--records", "2", "--queries", "1", "--width", str(WIDTH)]
    assert cli.main([*arguments, "--height", str(HEIGHT)]) == 0
    out = capsys.readouterr().out
    assert "geometric_retrieval" in out and "model loads per query 0" in out
