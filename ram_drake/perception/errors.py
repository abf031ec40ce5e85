"""Typed errors of the perception stages; each message says what is wrong and how to fix it."""

from __future__ import annotations


class PerceptionError(ValueError):
    """An input to a perception stage is unusable (empty mask, unknown task, bad image shape...)."""


class WeightsNotFoundError(RuntimeError):
    """A feature backend's model weights are not on this machine; the message says what to put where."""


class WeightsFileError(RuntimeError):
    """A weights file exists but is not a checkpoint the backend can load (wrong format or model)."""


class DepthError(PerceptionError):
    """Depth is missing or invalid where lifting needs it."""
