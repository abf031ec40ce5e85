"""Safety of the real robot's drivers, as plain functions and small classes (no Drake, no sockets).

Both hardware arm drivers (libfranka and LCM) apply the same rules, as the real robot's own drivers
do: no command leaves before a measured state has arrived (and the wait has a timeout); a command
that is not finite is rejected, never sent; commands are limited to the Panda's torque and
torque-rate limits before they are sent; a watchdog stops the arm when the measured state is older
than its limit; a reflex of the robot is reported with the robot's own error list; and after a stop
the robot stays stopped until an explicit recovery.

Every stop is a `RobotFault`: the driver raises it out of the simulator (ending the episode) after
the arm has been told to stop.
"""

from __future__ import annotations

import numpy as np

from ram_drake import panda


class RobotFault(RuntimeError):  # noqa: N818 (the base of the stops below, each named ...Error)
    """The real robot was stopped (or could not be started); the message says why and what to do."""


class FirstStateTimeout(RobotFault):
    """No measured state arrived from the robot within the driver's first-state timeout."""


class StaleStateError(RobotFault):
    """The newest measured state is older than the watchdog's limit: the arm was stopped."""

    def __init__(self, age: float, limit: float, what: str):
        super().__init__(
            f"{what}: the newest measured state is {age * 1e3:.0f} ms old (watchdog limit "
            f"{limit * 1e3:.0f} ms); the arm was stopped"
        )
        self.age = age
        self.limit = limit


class StaleCommandError(RobotFault):
    """The diagram's torque commands stopped arriving in time: the 1 kHz loop braked and stopped."""


class InvalidCommandError(RobotFault):
    """A torque command was not finite (NaN or Inf) or had the wrong size; it was not sent."""


class ReflexError(RobotFault):
    """The robot stopped itself (a libfranka reflex); `errors` lists the robot's error flags."""

    def __init__(self, message: str, errors: list[str]):
        listed = ", ".join(errors) if errors else "no error flags reported"
        super().__init__(f"{message} [robot errors: {listed}]; run `ram-drake hardware recover` to clear")
        self.errors = list(errors)


class RobotConnectionError(RobotFault):
    """The connection to the robot was lost or refused."""


def checked_torque(tau: np.ndarray, what: str = "torque command") -> np.ndarray:
    """The command as a float array of 7, or InvalidCommandError if it is malformed or not finite."""
    tau = np.asarray(tau, dtype=float).reshape(-1)
    if tau.shape != (panda.NUM_JOINTS,):
        raise InvalidCommandError(f"{what} has {tau.size} entries; the Panda takes {panda.NUM_JOINTS}")
    if not np.all(np.isfinite(tau)):
        raise InvalidCommandError(f"{what} is not finite ({tau.tolist()}); it was not sent")
    return tau


# Commands stay this far inside the robot's torque-rate limit, as libfranka's own limiter keeps them
# (its kLimitEps): a step of exactly 1 Nm in a 1 ms cycle was read by the stand-in as "-1000 Nm/s,
# limit 1000 Nm/s" and aborted the motion with controller_torque_discontinuity.
RATE_LIMIT_EPSILON = 1e-3  # Nm/s


def limited_torque(
    tau: np.ndarray,
    tau_previous: np.ndarray,
    dt: float,
    tau_max: np.ndarray = panda.TAU_MAX,
    dtau_max: float = panda.DTAU_MAX - RATE_LIMIT_EPSILON,
) -> np.ndarray:
    """The command moved at most dtau_max * dt (Nm) from the previous one, then clipped to |tau| <= tau_max.

    This is what leaves for the robot every cycle: the Panda aborts on torques beyond tau_max or
    steps beyond its 1000 Nm/s (1 Nm per 1 ms cycle).
    """
    step = dtau_max * dt
    tau = np.asarray(tau_previous, dtype=float) + np.clip(tau - tau_previous, -step, step)
    return np.clip(tau, -tau_max, tau_max)


def braking_torque(dq: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """The stop command in torque mode: joint damping only (the robot compensates gravity itself)."""
    return -np.asarray(damping, dtype=float) * np.asarray(dq, dtype=float)


class StateWatchdog:
    """Trips when the newest measured state is older than `limit` seconds (wall clock)."""

    def __init__(self, limit: float, what: str):
        if not limit > 0:
            raise ValueError(f"{what}: the watchdog limit must be > 0 s, got {limit}")
        self.limit = limit
        self.what = what

    def check(self, received_at: float, now: float) -> None:
        """Raise StaleStateError when the state received at `received_at` is too old at `now`."""
        age = now - received_at
        if age > self.limit:
            raise StaleStateError(age, self.limit, self.what)
