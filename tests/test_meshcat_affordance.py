"""Meshcat recordings of `simulate` show the affordance: the contact, the direction arrow and the grasp.

recording.html is loaded in headless Debian chromium (driven by Playwright) and the objects are found
by path in the viewer's own scene tree (window.viewer.scene_tree), hidden at the recording's start
and shown, where the episode put them, at its end. The episodes stop once the grasp is planned.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from ram_drake import cli
from ram_drake.evaluation.episode import prepare_task_episode, run_task_episode
from ram_drake.messages import Phase, SequencerStatus, WorldAffordance
from ram_drake.systems.affordance_visualizer import GROUPS, AffordanceVisualizer
from tests.doubles.demonstrations import PLANNED_BY_S, TARGET_SEED, TASK, drawer_demonstrations
from tests.doubles.perception import default_backend

PIECES = {  # path under /drake/affordance -> the three.js geometry drawn there
    ("contact",): "SphereGeometry",
    ("direction", "shaft"): "CylinderGeometry",
    ("direction", "head"): "CylinderGeometry",  # MeshcatCone: a cylinder with a point
    ("grasp", "x"): "CylinderGeometry",
    ("grasp", "y"): "CylinderGeometry",
    ("grasp", "z"): "CylinderGeometry",
    ("grasp", "fingers", "left"): "BoxGeometry",
    ("grasp", "fingers", "right"): "BoxGeometry",
    ("grasp", "palm"): "BoxGeometry",
}

# Walks the viewer's scene tree by child name (SceneNode.find would create missing nodes), seeks the
# recording's animation to a time and reports each group's pose (its local matrix: /drake and
# /drake/affordance carry no transform) and visibility, and each piece's geometry type.
READ_SCENE = """([pieces, time]) => {
    const node = (path) => path.reduce((n, name) => n && n.children[name], viewer.scene_tree);
    viewer.animator.seek(time);
    const groups = {};
    for (const group of ["contact", "direction", "grasp"]) {
        const found = node(["drake", "affordance", group]);
        groups[group] = found && {visible: found.object.visible, matrix: found.object.matrix.toArray()};
    }
    const geometry = pieces.map((path) => {
        const found = node(["drake", "affordance", ...path, "<object>"]);
        return found && found.object.geometry ? found.object.geometry.type : null;
    });
    return {groups, geometry};
}"""


def read_recording(browser, path, time: float) -> dict:
    """The affordance's objects in the recording at `path`, its animation at `time` (s)."""
    page = browser.new_page()
    page.set_default_timeout(30_000)
    try:
        page.goto(path.as_uri())
        # The recording's commands are decoded asynchronously; the animation is the last of them.
        page.wait_for_function("() => window.viewer && viewer.animator.actions.length > 0")
        return page.evaluate(READ_SCENE, [[list(piece) for piece in PIECES], time])
    finally:
        page.close()


def check_recording(browser, result: dict) -> None:
    """The recording of an episode shows its affordance and grasp, placed as the result says."""
    recording = Path(result["outputs"]["meshcat recording"])
    start = read_recording(browser, recording, 0.0)
    assert start["geometry"] == list(PIECES.values())
    assert not any(group["visible"] for group in start["groups"].values())  # nothing perceived yet
    end = read_recording(browser, recording, result["sim_time_s"])
    groups = {name: np.array(group["matrix"]).reshape(4, 4).T for name, group in end["groups"].items()}
    assert all(group["visible"] for group in end["groups"].values())
    used = result["affordance_world"]
    np.testing.assert_allclose(groups["contact"][:3, 3], used["contact"], atol=1e-5)
    np.testing.assert_allclose(groups["direction"][:3, 3], used["contact"], atol=1e-5)
    np.testing.assert_allclose(groups["direction"][:3, 2], used["direction"], atol=1e-5)  # the arrow's z
    grasp = result["diagnostics"]["execution"]["grasp"]
    distance = np.linalg.norm(groups["grasp"][:3, 3] - np.asarray(used["contact"]))
    assert distance == pytest.approx(grasp["distance_to_contact_m"], abs=1e-5)


@pytest.mark.slow
def test_a_simulate_recording_shows_the_oracle_affordance_and_the_grasp(browser, tmp_path):
    result = run_task_episode(
        TASK, TARGET_SEED, "memory", "oracle", out_dir=tmp_path, record_meshcat=True, time_limit=PLANNED_BY_S
    )
    assert result.diagnostics.execution.grasp.found
    check_recording(browser, result.to_dict())


@pytest.mark.slow
def test_a_one_shot_simulate_recording_shows_the_transferred_affordance(browser, tmp_path, monkeypatch):
    import ram_drake.perception.features as features

    backend = default_backend()
    monkeypatch.setattr(features, "make_backend", lambda name, **options: backend)
    image, mask, clicks = drawer_demonstrations()
    Image.fromarray(image).save(tmp_path / "demo.png")
    Image.fromarray(mask.astype(np.uint8) * 255).save(tmp_path / "demo_mask.png")
    start, end = (",".join(f"{value:.1f}" for value in uv) for uv in clicks["drawer1_slide"])
    argv = ["simulate", "--task", TASK, "--seed", str(TARGET_SEED), "--split", "memory",
            "--demo", str(tmp_path / "demo.png"), "--demo-start", start, "--demo-end", end,
            "--demo-mask", str(tmp_path / "demo_mask.png"), "--duration", str(PLANNED_BY_S),
            "--out", str(tmp_path / "out"), "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["affordance"] == "oneshot" and result["demonstration"]["source"] == "custom"
    assert result["demonstration"]["provenance"]["image"] == str(tmp_path / "demo.png")
    assert (tmp_path / "out" / "perception.png").is_file()  # the panel, as for a RAM episode
    check_recording(browser, result)


def test_the_visualizer_draws_every_piece_and_joins_the_episode_diagram_only_with_meshcat():
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    builder = DiagramBuilder()
    visualizer = builder.AddSystem(AffordanceVisualizer(meshcat))
    affordance = WorldAffordance(np.array([0.5, 0.0, 0.3]), np.array([-1.0, 0.0, 0.0]))
    status = SequencerStatus(Phase.PREGRASP, "", affordance, None, ())
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(status)))
    builder.Connect(source.get_output_port(), visualizer.get_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    assert not meshcat.HasPath("/drake/affordance")
    diagram.ExecuteInitializationEvents(context)
    for piece in PIECES:
        assert meshcat.HasPath("/drake/affordance/" + "/".join(piece)), piece
    assert [visualizer.path(group) for group in GROUPS] == [f"affordance/{g}" for g in GROUPS]
    # In the episode diagram it comes with Meshcat, and only then.
    run = prepare_task_episode(TASK, TARGET_SEED, "memory", "oracle", record_meshcat=False)
    assert not run.diagram.HasSubsystemNamed("affordance_visualizer")
