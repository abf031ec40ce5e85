"""The Franka Hand over libfranka's gripper interface, with the station's hand.* ports.

Gripper commands block until the fingers stop (up to seconds), so two threads serve the hand: one
reads the width continuously, one carries out the newest target (move to open, grasp with the force
limit to close). The connection opens when the simulator initialises and closes with close().
"""

from __future__ import annotations

import threading
import time
import weakref

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ram_drake import panda
from ram_drake.station.hand_sim_driver import is_holding
from ram_drake.station.safety import FirstStateTimeout, RobotConnectionError
from ram_drake.station.scenario import FrankaHandLibfrankaDriver

TARGET_TOLERANCE = 0.001  # m: targets closer than this to the last one are the same target
RATE_FILTER = 0.3  # weight of the newest difference in the width-rate estimate


class HandLink:
    """The gripper connection and its two threads (reader, commander); no Drake."""

    def __init__(self, config: FrankaHandLibfrankaDriver):
        self._config = config
        self._gripper = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._width = np.nan
        self._rate = 0.0
        self._target: tuple[float, float] | None = None  # (width m, force N), newest request
        self._done: tuple[float, float] | None = None  # the last target carried out
        self._error: Exception | None = None
        self._closing = False
        self._threads: list[threading.Thread] = []

    def start(self) -> float:
        """Connect and return the first measured width, or raise FirstStateTimeout/RobotConnectionError."""
        import pylibfranka

        self.close()
        self._closing, self._error, self._target, self._done = False, None, None, None
        address = self._config.robot_ip
        result: dict = {}

        def connect() -> None:
            try:
                gripper = pylibfranka.Gripper(address)
                if self._config.homing:
                    gripper.homing()
                result["state"] = gripper.read_once()
                result["gripper"] = gripper
            except Exception as error:  # noqa: BLE001 (reported as a typed error below)
                result["error"] = error

        connector = threading.Thread(target=connect, daemon=True)
        connector.start()
        connector.join(self._config.first_state_timeout)
        if "error" in result:
            raise RobotConnectionError(f"the Franka Hand at {address}: {result['error']}")
        if "state" not in result:
            raise FirstStateTimeout(
                f"no state from the Franka Hand at {address} within {self._config.first_state_timeout:.1f} s"
            )
        self._gripper = result["gripper"]
        self._width = float(result["state"].width)
        self._threads = [
            threading.Thread(target=self._read, name="hand-reader", daemon=True),
            threading.Thread(target=self._command, name="hand-commander", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        return self._width

    def latest(self) -> tuple[float, float]:
        """(width m, width rate m/s), or the connection's error."""
        with self._lock:
            if self._error is not None:
                raise RobotConnectionError(f"the Franka Hand at {self._config.robot_ip}: {self._error}")
            return self._width, self._rate

    def request(self, width: float, force: float) -> None:
        """Ask for an opening (m) with a force limit (N); carried out when the hand is free."""
        width = float(np.clip(width, 0.0, panda.HAND_OPENING_MAX))
        force = float(np.clip(force, 0.0, panda.GRASP_FORCE_MAX))
        with self._changed:
            last = self._target
            if last is None or abs(last[0] - width) > TARGET_TOLERANCE or abs(last[1] - force) > 1.0:
                self._target = (width, force)
                self._changed.notify_all()

    def close(self) -> None:
        with self._changed:
            self._closing = True
            self._changed.notify_all()
        gripper = self._gripper
        if gripper is not None:
            try:
                gripper.stop()
            except Exception:  # noqa: BLE001 (closing: nothing left to stop)
                pass
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads = []
        self._gripper = None

    def _read(self) -> None:
        previous = None
        while not self._closing:
            try:
                state = self._gripper.read_once()
            except Exception as error:  # noqa: BLE001
                with self._lock:
                    self._error = error
                return
            now = time.monotonic()
            with self._lock:
                width = float(state.width)
                if previous is not None and now > previous[0]:
                    rate = (width - previous[1]) / (now - previous[0])
                    self._rate = (1 - RATE_FILTER) * self._rate + RATE_FILTER * rate
                self._width = width
            previous = (now, width)
            time.sleep(self._config.update_period / 2)

    def _command(self) -> None:
        while True:
            with self._changed:
                while not self._closing and (self._target is None or self._target == self._done):
                    self._changed.wait()
                if self._closing:
                    return
                width, force = target = self._target
                current = self._width
            try:
                if width < current - TARGET_TOLERANCE:
                    # Closing: a grasp of any object between the target and fully open counts.
                    self._gripper.grasp(width, self._config.speed, force, 0.005, panda.HAND_OPENING_MAX)
                else:
                    self._gripper.move(width, self._config.speed)
            except Exception as error:  # noqa: BLE001
                if self._closing:
                    return
                with self._lock:
                    self._error = error
                return
            with self._lock:
                self._done = target


class FrankaHandLibfrankaDriverSystem(LeafSystem):
    """The Franka Hand through libfranka, with the station's hand.* ports.

    .. pydrake_system::

        name: FrankaHandLibfrankaDriverSystem
        input_ports:
        - position_commanded
        - force_limit
        output_ports:
        - state_measured
        - grasp_state

    position_commanded: finger opening (m); force_limit: grasp force (N). state_measured: [width m,
    width rate m/s]; grasp_state: 1 while holding (closing, stopped short of the command), else 0.
    """

    def __init__(self, config: FrankaHandLibfrankaDriver):
        super().__init__()
        self._link = HandLink(config)
        weakref.finalize(self, self._link.close)
        self._position = self.DeclareVectorInputPort("position_commanded", 1)
        self._force = self.DeclareVectorInputPort("force_limit", 1)
        self._state = self.DeclareDiscreteState(2)
        self.DeclareInitializationDiscreteUpdateEvent(self._Connect)
        self.DeclarePeriodicDiscreteUpdateEvent(config.update_period, 0.0, self._Exchange)
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("state_measured", 2, self._CalcState, ticket)
        self.DeclareVectorOutputPort(
            "grasp_state", 1, self._CalcGraspState, ticket | {self._position.ticket()}
        )

    def close(self) -> None:
        self._link.close()

    def _Connect(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(self._state, [self._link.start(), 0.0])

    def _Exchange(self, context: Context, discrete_state: DiscreteValues) -> None:
        width, rate = self._link.latest()
        self._link.request(self._position.Eval(context)[0], self._force.Eval(context)[0])
        discrete_state.set_value(self._state, [width, rate])

    def _CalcState(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._state).get_value())

    def _CalcGraspState(self, context: Context, output: BasicVector) -> None:
        width, rate = context.get_discrete_state(self._state).get_value()
        output.SetFromVector([float(is_holding(width, rate, self._position.Eval(context)[0]))])


def make_hand_libfranka_driver(config: FrankaHandLibfrankaDriver) -> FrankaHandLibfrankaDriverSystem:
    driver = FrankaHandLibfrankaDriverSystem(config)
    driver.set_name("hand_libfranka_driver")
    return driver
