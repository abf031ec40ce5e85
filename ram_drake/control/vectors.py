"""Argument checking shared by the control laws and the trajectory generator."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_vector(
    name: str,
    value: np.ndarray | Sequence[float] | float,
    n: int,
    error: type[Exception] = ValueError,
    *,
    scalar: bool = False,
    finite: bool = True,
) -> np.ndarray:
    """value as an (n,) float array, or `error` naming `name` and what is wrong.

    scalar: a scalar stands for n equal entries (gains). finite=False leaves finiteness to the
    caller: the impedance laws check their result once per tick instead of every input.
    """
    vector = np.asarray(value, dtype=float)
    if vector.shape != (n,):
        vector = np.full(n, float(vector)) if scalar and vector.ndim == 0 else vector.reshape(-1)
        if vector.shape != (n,):
            raise error(f"{name} must have {n} entries, got shape {np.shape(value)}")
    if finite and not np.all(np.isfinite(vector)):
        raise error(f"{name} must be finite, got {vector}")
    return vector
