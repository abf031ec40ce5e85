"""The package's layering: the types that cross layers, the control laws and perception import no Drake."""

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ram_drake"

# Modules that must import without pydrake (directly or through what they import).
DRAKE_FREE = (
    "ram_drake.messages",
    "ram_drake.control.sequencing",
    "ram_drake.control.impedance",
    "ram_drake.control.impedance_config",
    "ram_drake.control.trajectory",
    "ram_drake.control.grasp",
    "ram_drake.perception.retrieval",
    "ram_drake.perception.transfer",
    "ram_drake.perception.lifting",
)


def runtime_pydrake_imports(path: Path) -> list[int]:
    """Lines of a module's pydrake imports that run (those under `if TYPE_CHECKING:` do not)."""
    tree = ast.parse(path.read_text())
    type_only = {
        id(node)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and ast.unparse(block.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
        for statement in block.body
        for node in ast.walk(statement)
    }
    lines = []
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "pydrake":
            lines.append(node.lineno)
        if isinstance(node, ast.Import) and any(
            alias.name.split(".")[0] == "pydrake" for alias in node.names
        ):
            lines.append(node.lineno)
    return lines


def test_control_imports_drake_only_for_inverse_kinematics():
    offenders = {
        path.name: lines
        for path in sorted((PACKAGE / "control").glob("*.py"))
        if path.name != "ik.py" and (lines := runtime_pydrake_imports(path))
    }
    assert offenders == {}, f"control/ modules other than ik.py import pydrake at these lines: {offenders}"


def test_messages_control_laws_and_perception_load_without_drake():
    code = (
        "import importlib, sys\n"
        f"for name in {DRAKE_FREE!r}:\n"
        "    importlib.import_module(name)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules if m.startswith('pydrake')}))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]", f"importing {DRAKE_FREE} loaded pydrake"
