"""Draw a Drake diagram's graph as DOT text or, with Graphviz's `dot` installed, as SVG."""

import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram


def write_diagram_graph(diagram: Diagram, path: str | Path, depth: int = 1) -> Path:
    """Write `diagram`'s graph to path (.svg rendered by Graphviz, .dot as text)."""
    path = Path(path)
    dot_text = diagram.GetGraphvizString(max_depth=depth)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".dot":
        path.write_text(dot_text)
        return path
    if path.suffix != ".svg":
        raise ValueError(f"diagram output {path} must end in .svg or .dot")
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError(
            "Graphviz's `dot` is not installed (apt-get install graphviz; scripts/setup does it); "
            f"or write {path.with_suffix('.dot')} instead"
        )
    svg = subprocess.run([dot, "-Tsvg"], input=dot_text, capture_output=True, text=True, check=True)
    path.write_text(svg.stdout)
    return path
