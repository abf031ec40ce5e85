"""A grasp planner for the state machine's tests: returns what it was given, or raises."""

from __future__ import annotations


class Planner:
    """Counts its calls; returns `result` (an (affordance, plan) pair), or raises `error`."""

    def __init__(self, result=None, error: Exception | None = None):
        self.calls = 0
        self.result = result
        self.error = error

    def __call__(self):
        self.calls += 1
        if self.error is not None:
            raise self.error
        return self.result
