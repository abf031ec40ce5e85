"""Feature backends behind one interface (base.FeatureBackend); make_backend builds one by name."""

from __future__ import annotations

from typing import Any

from ram_drake.fields import check_fields

BACKEND_CLASSES = {
    "default": ("ram_drake.perception.features.default", "DefaultBackend"),
    "clip": ("ram_drake.perception.features.clip", "ClipBackend"),
    "dift": ("ram_drake.perception.features.dift", "DiftBackend"),
    "dinov2": ("ram_drake.perception.features.dinov2", "Dinov2Backend"),
    "sd_dinov2": ("ram_drake.perception.features.sd_dinov2", "SdDinov2Backend"),
}
BACKEND_NAMES = tuple(BACKEND_CLASSES)


def make_backend(name: str = "default", **options: Any):
    """Build a backend by name (loads its models: seconds). options go to the backend's constructor.

    default: offline EfficientNet-Lite0 + MiniLM (weights from PyPI packages). clip, dift, dinov2,
    sd_dinov2: foundation models loaded from a local weights directory or the Hugging Face cache
    (options such as model_dir=...); a WeightsNotFoundError says what to download and where.
    """
    import importlib

    from ram_drake.perception.errors import PerceptionError

    if name not in BACKEND_CLASSES:
        raise PerceptionError(f"unknown feature backend {name!r}; choose one of {', '.join(BACKEND_NAMES)}")
    module_name, class_name = BACKEND_CLASSES[name]
    backend_class = getattr(importlib.import_module(module_name), class_name)
    # semantic (a FeatureBackend) and text_encoder (a MiniLMTextEncoder) take loaded objects, never the
    # text of a --backend-option KEY=VALUE.
    values = [key for key in OBJECT_OPTIONS if isinstance(options.get(key), (str, int, float, bool))]
    if values:
        raise PerceptionError(
            f"backend option {', '.join(values)} takes a loaded model object, not a value; "
            "build that object in Python and pass it to the backend's constructor"
        )
    accepted = constructor_options(backend_class)
    if name == "sd_dinov2":  # its **dift_options go to DiftBackend
        from ram_drake.perception.features.dift import DiftBackend

        accepted += [key for key in constructor_options(DiftBackend) if key not in accepted + ["model_dir"]]
    check_fields(options, (), accepted, f"backend {name!r} options", PerceptionError)
    return backend_class(**options)


OBJECT_OPTIONS = ("semantic", "text_encoder")


def constructor_options(backend_class) -> list[str]:
    """The named keyword parameters of a backend's constructor (less self and **kwargs)."""
    import inspect

    return [
        key
        for key, parameter in inspect.signature(backend_class.__init__).parameters.items()
        if key != "self"
        and parameter.kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)
    ]


def parse_backend_options(items: list[str]) -> dict[str, Any]:
    """KEY=VALUE strings -> options (ints, floats, true/false/none parsed; the rest stay strings)."""
    from ram_drake.perception.errors import PerceptionError

    options: dict[str, Any] = {}
    for item in items:
        key, separator, text = item.partition("=")
        if not separator or not key.isidentifier():
            raise PerceptionError(
                f"backend option {item!r} must look like KEY=VALUE, e.g. model_dir=/models/sd"
            )
        lowered = text.lower()
        if lowered in ("true", "false"):
            value: Any = lowered == "true"
        elif lowered == "none":
            value = None
        else:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    value = text
        options[key] = value
    return options
