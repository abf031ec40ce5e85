"""Where ram_drake's models live, and a Parser that resolves package://ram_drake_models/..."""

import os
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

MODELS_ENV = "RAM_DRAKE_MODELS"  # optional override: a directory holding package.xml


def models_dir() -> Path:
    """The ram_drake_models package directory (the repository's models/, or $RAM_DRAKE_MODELS)."""
    path = Path(os.environ.get(MODELS_ENV, Path(__file__).resolve().parents[2] / "models"))
    if not (path / "package.xml").is_file():
        raise FileNotFoundError(
            f"ram_drake_models not found at {path} (no package.xml); install ram_drake in editable "
            f"mode from its repository or set {MODELS_ENV} to the models/ directory"
        )
    return path


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser for `plant` that knows package://ram_drake_models."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(models_dir() / "package.xml"))
    return parser
