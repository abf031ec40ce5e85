"""Drake systems that misbehave on purpose: a diagram that stalls, a controller that sends what no driver
may send, a source whose output raises."""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem


class Stall(LeafSystem):
    """Blocks the diagram once, at t = `at`, for `seconds` of wall time (a planner, a busy computer)."""

    def __init__(self, at: float, seconds: float):
        super().__init__()
        self.DeclarePeriodicPublishEvent(0.01, 0.0, self._Publish)
        self._at, self._seconds, self._stalled = at, seconds, False

    def _Publish(self, context) -> None:
        if context.get_time() >= self._at and not self._stalled:
            self._stalled = True
            time.sleep(self._seconds)


class VectorAfter(LeafSystem):
    """`value` from t = 0, NaN from t = `nan_at` (e.g. a faulty controller's torques)."""

    def __init__(self, value: np.ndarray, nan_at: float):
        super().__init__()
        self.DeclareVectorOutputPort("y", len(value), self._Calc, {self.time_ticket()})
        self._value, self._nan_at = np.asarray(value, float), nan_at

    def _Calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(
            self._value if context.get_time() < self._nan_at else np.full_like(self._value, np.nan)
        )


class RaisingSource(LeafSystem):
    """An abstract output port named `name` (whose values look like `model`) that raises `error`
    whenever it is evaluated."""

    def __init__(self, name: str, model, error: Exception):
        super().__init__()
        self._error = error
        self.DeclareAbstractOutputPort(name, lambda: AbstractValue.Make(model), self._Calc)

    def _Calc(self, context, value):
        raise self._error
