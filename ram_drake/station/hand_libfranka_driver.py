"""The Franka Hand over libfranka's gripper interface, with the station's hand.* ports.

The gripper client runs in a process of its own (ram_drake.station.libfranka_hand_process: its
reads hold the GIL while they wait); this LeafSystem reads the newest width from it and hands it the
newest target. The connection opens when the simulator initialises and closes with close().
"""

from __future__ import annotations

import time
import weakref

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ram_drake import panda
from ram_drake.station.hand_sim_driver import is_holding
from ram_drake.station.libfranka_hand_process import start_hand_process
from ram_drake.station.safety import FirstStateTimeout, RobotConnectionError
from ram_drake.station.scenario import FrankaHandLibfrankaDriver

TARGET_TOLERANCE = 0.001  # m: targets closer than this to the last one are the same target
RATE_FILTER = 0.3  # weight of the newest difference in the width-rate estimate


class HandLink:
    """The gripper client's process (ram_drake.station.libfranka_hand_process) seen from the diagram."""

    def __init__(self, config: FrankaHandLibfrankaDriver):
        self._config = config
        self._process = None
        self._last_target: tuple[float, float] | None = None
        self._previous: tuple[float, float] | None = None  # (wall time, width) of the last reading
        self._rate = 0.0

    def start(self) -> float:
        """Start the client; the first measured width, or FirstStateTimeout / RobotConnectionError."""
        self.close()
        c = self._config
        self._process, self._shared, self._sender, self._closing, self._failures = start_hand_process(
            c.robot_ip, c.speed, c.homing
        )
        self._last_target, self._previous, self._rate = None, None, 0.0
        deadline = time.monotonic() + c.first_state_timeout
        while self._shared[2] == 0.0:
            if time.monotonic() > deadline or not self._process.is_alive():
                self.close()
                raise FirstStateTimeout(
                    f"no state from the Franka Hand at {c.robot_ip} within {c.first_state_timeout:.1f} s"
                )
            time.sleep(0.01)
        return self.latest()[0]

    def latest(self) -> tuple[float, float]:
        """(width m, width rate m/s), or the client's error."""
        if self._process is None:
            raise RobotConnectionError(f"the Franka Hand at {self._config.robot_ip}: not started")
        with self._shared.get_lock():
            width, stamp, status = self._shared[:]
        if status < 0:
            message = self._failures.get(timeout=1.0) if not self._failures.empty() else "failed"
            raise RobotConnectionError(f"the Franka Hand at {self._config.robot_ip}: {message}")
        if self._previous is not None and stamp > self._previous[0]:
            rate = (width - self._previous[1]) / (stamp - self._previous[0])
            self._rate = (1 - RATE_FILTER) * self._rate + RATE_FILTER * rate
        if self._previous is None or stamp > self._previous[0]:
            self._previous = (stamp, width)
        return width, self._rate

    def request(self, width: float, force: float) -> None:
        """Ask for an opening (m) with a force limit (N); carried out when the hand is free."""
        width = float(np.clip(width, 0.0, panda.HAND_OPENING_MAX))
        force = float(np.clip(force, 0.0, panda.GRASP_FORCE_MAX))
        last = self._last_target
        if last is None or abs(last[0] - width) > TARGET_TOLERANCE or abs(last[1] - force) > 1.0:
            self._sender.send((width, force))
            self._last_target = (width, force)

    def close(self) -> None:
        process, self._process = self._process, None
        if process is None:
            return
        self._closing.set()
        process.join(timeout=5.0)
        if process.is_alive():
            process.kill()
            process.join(timeout=5.0)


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
