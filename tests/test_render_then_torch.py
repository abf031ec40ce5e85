"""Rendering with Drake's VTK (Mesa's LLVM) and then loading transformers must not crash the process.

torch's CUDA wheels carry triton, whose own LLVM segfaults when imported after Mesa's; transformers
probes for it. ram_drake marks triton absent on import (see ram_drake/__init__.py).
"""

import subprocess
import sys
from pathlib import Path

SCRIPT = """
import numpy as np
import ram_drake
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeStation
station = MakeStation(load_scenario(sys.argv[1], "Smoke"))
context = station.CreateDefaultContext()
station.GetOutputPort("camera0.rgb_image").Eval(context)   # VTK renders: Mesa's LLVM is loaded
import sentence_transformers  # noqa: F401  (transformers imports torch._dynamo, which probes triton)
print("alive")
"""


def test_render_then_import_transformers():
    scenario = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
    result = subprocess.run(
        [sys.executable, "-c", "import sys\n" + SCRIPT, str(scenario)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith("alive")
