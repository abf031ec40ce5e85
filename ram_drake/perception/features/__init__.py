"""Feature backends behind one interface (base.FeatureBackend); make_backend builds one by name."""

from __future__ import annotations

from typing import Any

BACKEND_NAMES = ("default", "clip", "dift", "dinov2", "sd_dinov2")


def make_backend(name: str = "default", **options: Any):
    """Build a backend by name (loads its models: seconds). options go to the backend's constructor.

    default: offline EfficientNet-Lite0 + MiniLM (weights from PyPI packages). clip, dift, dinov2,
    sd_dinov2: foundation models loaded from a local weights directory or the Hugging Face cache
    (options such as model_dir=...); a WeightsNotFoundError says what to download and where.
    """
    if name == "default":
        from ram_drake.perception.features.default import DefaultBackend

        return DefaultBackend(**options)
    if name == "clip":
        from ram_drake.perception.features.clip import ClipBackend

        return ClipBackend(**options)
    if name == "dift":
        from ram_drake.perception.features.dift import DiftBackend

        return DiftBackend(**options)
    if name == "dinov2":
        from ram_drake.perception.features.dinov2 import Dinov2Backend

        return Dinov2Backend(**options)
    if name == "sd_dinov2":
        from ram_drake.perception.features.sd_dinov2 import SdDinov2Backend

        return SdDinov2Backend(**options)
    from ram_drake.perception.errors import PerceptionError

    raise PerceptionError(f"unknown feature backend {name!r}; choose one of {', '.join(BACKEND_NAMES)}")
