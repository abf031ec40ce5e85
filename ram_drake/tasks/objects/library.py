"""The object library: per category, parameters sampled from an instance seed, and the model they make.

    params = sample_parameters("drawer", instance_seed=3)      # deterministic per (category, seed)
    description = generate_object("drawer", params, cache_dir)  # writes drawer_<hash>.sdf (+ .yaml)

Generated files are keyed by a hash of the parameters, so the same instance is written once and
any number of processes may share a cache directory (files are written atomically).
Sizes are tabletop-scaled (a refrigerator is 0.75-0.9 m tall) so every object fits the camera's view
and the Panda's reach; masses come from realistic densities (ram_drake.tasks.objects.sdf_model).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ram_drake.tasks.objects import articulated, pickable
from ram_drake.tasks.objects.sdf_model import Box, Link, model_sdf
from ram_drake.tasks.objects.spec import ObjectDescription

ARTICULATED = ("drawer", "cabinet", "microwave", "dishwasher", "refrigerator", "trashcan")
PICKABLE = ("pot", "mug", "bowl", "bottle")
CATEGORIES = ARTICULATED + PICKABLE
CACHE_ENV = "RAM_DRAKE_CACHE"

WOODS = [(0.72, 0.55, 0.38, 1), (0.55, 0.38, 0.24, 1), (0.85, 0.75, 0.6, 1), (0.4, 0.27, 0.18, 1)]
PAINTS = [
    (0.93, 0.93, 0.9, 1),
    (0.3, 0.32, 0.35, 1),
    (0.55, 0.65, 0.7, 1),
    (0.75, 0.3, 0.25, 1),
    (0.35, 0.5, 0.38, 1),
]
APPLIANCES = [(0.92, 0.92, 0.92, 1), (0.7, 0.71, 0.72, 1), (0.15, 0.15, 0.16, 1), (0.85, 0.82, 0.75, 1)]
METALS = [(0.75, 0.75, 0.78, 1), (0.2, 0.2, 0.2, 1), (0.8, 0.65, 0.3, 1)]
GLAZES = [
    (0.95, 0.95, 0.92, 1),
    (0.2, 0.35, 0.7, 1),
    (0.8, 0.2, 0.2, 1),
    (0.3, 0.6, 0.35, 1),
    (0.95, 0.8, 0.3, 1),
    (0.25, 0.25, 0.28, 1),
]


class ObjectLibraryError(ValueError):
    """An unknown category or an unusable cache directory."""


def default_cache_dir() -> Path:
    """$RAM_DRAKE_CACHE/objects, else ~/.cache/ram_drake/objects."""
    root = Path(os.environ[CACHE_ENV]) if CACHE_ENV in os.environ else Path.home() / ".cache" / "ram_drake"
    return root / "objects"


def _check_category(category: str) -> None:
    if category not in CATEGORIES:
        raise ObjectLibraryError(f"unknown object category {category!r}; the library has {list(CATEGORIES)}")


def _rng(category: str, instance_seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(category.encode()), int(instance_seed)])


def _pick(rng: np.random.Generator, options: list) -> Any:
    return options[int(rng.integers(len(options)))]


def _u(rng: np.random.Generator, low: float, high: float) -> float:
    return round(float(rng.uniform(low, high)), 4)


def sample_parameters(category: str, instance_seed: int) -> dict[str, Any]:
    """The generator parameters of one instance (numbers, strings, RGBA tuples), per seed."""
    _check_category(category)
    rng = _rng(category, instance_seed)
    u = lambda low, high: _u(rng, low, high)  # noqa: E731
    if category == "drawer":
        num = int(rng.integers(1, 4))
        return dict(
            width=u(0.4, 0.55),
            depth=u(0.32, 0.38),
            height=u(0.13, 0.15) * num + 0.03,
            num_drawers=num,
            target_drawer=int(rng.integers(num)),
            handle=_pick(rng, ["bar", "bar", "knob"]),
            handle_length=u(0.1, 0.2),
            travel_fraction=u(0.6, 0.7),
            damping=u(3.0, 8.0),
            friction=u(1.0, 3.0),
            body_rgba=_pick(rng, WOODS + PAINTS),
            front_rgba=_pick(rng, WOODS + PAINTS),
            handle_rgba=_pick(rng, METALS),
        )
    if category in pickable_generators:
        return _sample_pickable(category, rng, u)
    common = dict(handle_rgba=_pick(rng, METALS), handle_along=u(0.4, 0.6))
    if category == "cabinet":
        return dict(
            common,
            width=u(0.32, 0.42),
            depth=u(0.28, 0.36),
            height=u(0.3, 0.45),
            hinge=_pick(rng, ["left", "right"]),
            door_width_fraction=1.0,
            door_thickness=0.018,
            door_density=600.0,
            handle=_pick(rng, ["bar", "knob"]),
            handle_length=u(0.1, 0.2),
            handle_inset=u(0.04, 0.06),
            range=u(1.75, 2.0),
            damping=u(0.2, 0.5),
            friction=u(0.1, 0.3),
            body_rgba=_pick(rng, WOODS + PAINTS),
            door_rgba=_pick(rng, WOODS + PAINTS),
        )
    if category == "microwave":
        return dict(
            common,
            width=u(0.45, 0.55),
            depth=u(0.32, 0.38),
            height=u(0.26, 0.32),
            hinge=_pick(rng, ["left", "left", "right"]),
            door_width_fraction=u(0.72, 0.8),
            door_thickness=0.03,
            door_density=500.0,
            handle="bar",
            handle_length=u(0.12, 0.2),
            handle_inset=u(0.025, 0.04),
            range=u(1.6, 1.9),
            damping=u(0.2, 0.4),
            friction=u(0.1, 0.3),
            body_rgba=_pick(rng, APPLIANCES),
            door_rgba=_pick(rng, APPLIANCES),
        )
    if category == "refrigerator":
        return dict(
            common,
            width=u(0.4, 0.5),
            depth=u(0.36, 0.4),
            height=u(0.75, 0.9),
            hinge="left",
            door_width_fraction=1.0,
            door_thickness=0.05,
            door_density=300.0,
            handle="bar",
            handle_length=u(0.2, 0.35),
            handle_inset=u(0.03, 0.05),
            range=u(1.75, 2.1),
            damping=u(0.8, 1.5),
            friction=u(0.3, 0.6),
            body_rgba=_pick(rng, APPLIANCES),
            door_rgba=_pick(rng, APPLIANCES),
        )
    if category == "dishwasher":
        return dict(
            common,
            width=u(0.42, 0.5),
            depth=u(0.34, 0.38),
            height=u(0.36, 0.44),
            hinge="bottom",
            counterbalance=u(0.75, 0.85),
            door_width_fraction=1.0,
            door_thickness=0.04,
            door_density=300.0,
            handle="bar",
            handle_length=u(0.2, 0.35),
            handle_inset=u(0.04, 0.06),
            range=u(1.45, 1.57),
            damping=u(2.0, 4.0),
            friction=u(1.0, 2.0),
            body_rgba=_pick(rng, APPLIANCES),
            door_rgba=_pick(rng, APPLIANCES),
        )
    return dict(  # trashcan
        common,
        width=u(0.25, 0.32),
        depth=u(0.25, 0.32),
        height=u(0.35, 0.45),
        hinge="back",
        door_width_fraction=1.0,
        door_thickness=0.015,
        door_density=400.0,
        handle=_pick(rng, ["bar", "knob"]),
        handle_length=u(0.08, 0.14),
        handle_inset=u(0.03, 0.05),
        range=u(1.6, 1.9),
        damping=u(0.05, 0.15),
        friction=u(0.02, 0.08),
        body_rgba=_pick(rng, PAINTS + METALS),
        door_rgba=_pick(rng, PAINTS + METALS),
    )


def _sample_pickable(category: str, rng: np.random.Generator, u) -> dict[str, Any]:
    if category == "mug":
        return dict(
            radius=u(0.038, 0.046),
            height=u(0.08, 0.105),
            wall=0.006,
            handle_reach=u(0.025, 0.035),
            handle_width=u(0.012, 0.018),
            handle_height=u(0.04, 0.06),
            density=1800.0,
            rgba=_pick(rng, GLAZES),
            handle_rgba=_pick(rng, GLAZES),
        )
    if category == "bowl":
        return dict(
            radius=u(0.065, 0.09), height=u(0.06, 0.075), wall=0.007, density=1200.0, rgba=_pick(rng, GLAZES)
        )
    if category == "pot":
        return dict(
            radius=u(0.07, 0.085),
            height=u(0.07, 0.095),
            wall=0.0015,
            handle_reach=u(0.03, 0.04),
            handle_width=u(0.018, 0.024),
            handle_height=u(0.045, 0.06),
            density=2700.0,
            rgba=_pick(rng, METALS),
            handle_rgba=_pick(rng, METALS),
        )
    return dict(
        radius=u(0.026, 0.032),
        body_height=u(0.13, 0.17),
        neck_radius=u(0.011, 0.014),
        neck_height=u(0.03, 0.045),
        density=700.0,
        rgba=_pick(rng, GLAZES + METALS),
        cap_rgba=_pick(rng, GLAZES),
    )


articulated_generators = {
    "drawer": articulated.drawer_cabinet,
    "cabinet": articulated.hinged_box,
    "microwave": articulated.hinged_box,
    "dishwasher": articulated.hinged_box,
    "refrigerator": articulated.hinged_box,
    "trashcan": articulated.hinged_box,
}
pickable_generators = {
    "pot": pickable.pot,
    "mug": pickable.mug,
    "bowl": pickable.bowl,
    "bottle": pickable.bottle,
}


def generate_object(
    category: str, params: dict[str, Any], cache_dir: str | Path | None = None
) -> ObjectDescription:
    """Write the model of one instance (SDF, plus its ObjectDescription as YAML) and describe it."""
    _check_category(category)
    key = hashlib.sha1(json.dumps([category, params], sort_keys=True).encode()).hexdigest()[:12]
    stem = f"{category}_{key}"
    comment = (
        f"GENERATED by ram_drake.tasks.objects.library ({category}): {json.dumps(params, sort_keys=True)}"
    )
    if category in articulated_generators:
        links, joints, joint_spec, handle, alternatives = articulated_generators[category](params)
        footprint = float(np.hypot(params["depth"], params["width"] / 2))
    else:
        link, handle = pickable_generators[category](params)
        links, joints, joint_spec, alternatives = [link], [], None, ()
        footprint = _footprint(link)
    sdf = model_sdf(category, links, joints, comment)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"{stem}.sdf"
    description = ObjectDescription(
        category=category,
        file=path.resolve().as_uri(),
        base_body=links[0].name,
        fixed=joint_spec is not None,
        joint=joint_spec,
        handle=handle,
        footprint_radius=footprint,
        parameters=params,
        alternatives=alternatives,
    )
    _write_once(path, sdf)
    _write_once(path.with_suffix(".yaml"), yaml.safe_dump(description.to_dict(), sort_keys=False))
    return description


def _footprint(link: Link) -> float:
    """Radius (m) about the body's z axis of a circle containing every part."""
    return max(
        float(np.hypot(*part.xyz[:2]))
        + (max(part.shape.size) / 2 if isinstance(part.shape, Box) else part.shape.radius)
        for part in link.parts
    )


def _write_once(path: Path, text: str) -> None:
    if path.is_file() and path.read_text() == text:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as f:
            f.write(text)
        os.replace(f.name, path)
    except OSError as error:
        raise ObjectLibraryError(
            f"cannot write generated object {path}: {error}; "
            f"pass a writable cache directory or set {CACHE_ENV}"
        ) from None
