"""The real `ram-drake` command in a subprocess: version, smoke scenarios, diagram drawing."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ram_drake import __version__

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "diagrams" / "default.yaml"


def ram_drake(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ram_drake.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def test_version():
    result = ram_drake("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"ram-drake {__version__}"


def test_the_command_turns_on_torch_huge_pages_unless_the_user_chose(monkeypatch):
    from ram_drake import cli

    monkeypatch.setattr(sys, "argv", ["ram-drake"])
    monkeypatch.delenv("THP_MEM_ALLOC_ENABLE", raising=False)
    cli.main([])  # no command: prints the help
    assert os.environ["THP_MEM_ALLOC_ENABLE"] == "1"
    monkeypatch.setenv("THP_MEM_ALLOC_ENABLE", "0")
    cli.main([])
    assert os.environ["THP_MEM_ALLOC_ENABLE"] == "0"


def test_defaults_scenario_without_meshcat(tmp_path):
    result = ram_drake(
        "simulate",
        "--scenario",
        str(SCENARIOS),
        "--scenario-name",
        "Smoke",
        "--no-meshcat",
        "--json",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["duration_s"] == pytest.approx(0.1, abs=1e-9)  # the simulator's own clock
    assert summary["tcp_drift_m"] < 1e-3
    assert (tmp_path / "result.json").is_file() and (tmp_path / "camera0.png").is_file()
    camera0 = np.asarray(Image.open(tmp_path / "camera0.png"))
    assert camera0.std() > 5  # a rendered scene, not a blank frame
    assert "meshcat recording" not in summary["outputs"]


def test_one_of_everything_with_a_meshcat_recording(tmp_path):
    result = ram_drake(
        "simulate",
        "--scenario",
        str(SCENARIOS),
        "--scenario-name",
        "OneOfEverything",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    recording = tmp_path / "recording.html"
    assert recording.is_file() and recording.stat().st_size > 10_000
    assert "<html" in recording.read_text()[:2000].lower()
    assert (tmp_path / "overhead.png").is_file()
    assert "meshcat recording:" in result.stdout


def test_bad_scenario_field_is_one_clear_line():
    result = ram_drake("simulate", "--scenario-text", "{simulation_durration: 1}", "--no-meshcat")
    assert result.returncode == 2
    assert "field 'simulation_durration'" in result.stderr
    assert "Traceback" not in result.stderr


def test_diagram_svg(tmp_path):
    out = tmp_path / "station.svg"
    result = ram_drake("diagram", "--scenario", str(SCENARIOS), "--scenario-name", "Smoke", "--out", str(out))
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "panda.torque_commanded" in text
