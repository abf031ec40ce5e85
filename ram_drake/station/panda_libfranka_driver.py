"""The real Panda's arm over libfranka: torque commands out, measured joint state in, at wall-clock rate.

libfranka's 1 kHz torque loop runs in a process of its own (ram_drake.station.libfranka_arm_loop);
this LeafSystem exchanges the newest state and command with it. The connection opens when the
simulator initialises (never when the station is built) and closes with close().
"""

from __future__ import annotations

import time
import weakref

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from ram_drake import panda
from ram_drake.station.libfranka_arm_loop import ArmLoop, ArmState, LoopSettings
from ram_drake.station.safety import (
    InvalidCommandError,
    StaleCommandError,
    StaleStateError,
    StateWatchdog,
    checked_torque,
)
from ram_drake.station.scenario import PandaLibfrankaDriver

N = panda.NUM_JOINTS


class PandaLibfrankaDriverSystem(LeafSystem):
    """The Panda through libfranka, with the station's panda.* ports.

    .. pydrake_system::

        name: PandaLibfrankaDriverSystem
        input_ports:
        - torque_commanded
        output_ports:
        - position_measured
        - velocity_estimated
        - state_estimated
        - torque_measured
        - torque_external

    torque_commanded: Nm, on top of the robot's own gravity compensation. torque_measured: the
    robot's measured joint torques. torque_external: the robot's external torque estimate in Drake's
    sign convention (libfranka's is the opposite). Every exchange_period the newest state is
    checked by the watchdog and the command (checked: finite) handed to the loop. A stop of any kind
    raises a RobotFault out of the simulator after the arm was told to stop.
    """

    def __init__(self, config: PandaLibfrankaDriver):
        super().__init__()
        self._config = config
        self._loop = ArmLoop(
            LoopSettings(
                robot_ip=config.robot_ip,
                command_timeout=config.command_timeout,
                brake_damping=np.asarray(config.brake_damping, dtype=float),
                loop_stiffness=np.asarray(config.loop_stiffness, dtype=float),
                loop_damping=np.asarray(config.loop_damping, dtype=float),
                collision_torque=np.asarray(config.collision_torque, dtype=float),
                collision_force=np.asarray(config.collision_force, dtype=float),
            ),
            first_state_timeout=config.first_state_timeout,
        )
        self._watchdog = StateWatchdog(config.state_timeout, f"the Panda at {config.robot_ip}")
        weakref.finalize(self, self._loop.close)
        self._torque = self.DeclareVectorInputPort("torque_commanded", N)
        # [q, dq, tau_J, tau_ext (Drake's sign)], as last received.
        self._state = self.DeclareDiscreteState(4 * N)
        self.DeclareInitializationDiscreteUpdateEvent(self._Connect)
        # Half a period after the controller's updates (same period): the command read at an exchange
        # was computed from exactly the state this driver reported at the previous one.
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.exchange_period, config.exchange_period / 2, self._Exchange
        )
        ticket = {self.discrete_state_ticket(self._state)}
        for name, rows in (
            ("position_measured", slice(0, N)),
            ("velocity_estimated", slice(N, 2 * N)),
            ("state_estimated", slice(0, 2 * N)),
            ("torque_measured", slice(2 * N, 3 * N)),
            ("torque_external", slice(3 * N, 4 * N)),
        ):
            self.DeclareVectorOutputPort(
                name,
                rows.stop - rows.start,
                lambda context, output, rows=rows: self._Output(context, output, rows),
                ticket,
            )

    def close(self) -> None:
        """Stop the arm (brake, end the motion) and close the connection; safe to call again."""
        self._loop.close()

    def _Connect(self, context: Context, discrete_state: DiscreteValues) -> None:
        self._loop.close()
        discrete_state.set_value(self._state, _state_vector(self._loop.start()))

    def _Exchange(self, context: Context, discrete_state: DiscreteValues) -> None:
        fault = self._loop.fault()
        if fault is not None:
            raise fault
        stopped = self._loop.stopped()
        if stopped is not None:
            raise StaleCommandError(
                f"the Panda at {self._config.robot_ip} was stopped by its 1 kHz loop ({stopped}; "
                f"command timeout {self._config.command_timeout * 1e3:.0f} ms): is the diagram running "
                "in real time?"
            )
        state = self._loop.latest()
        try:
            self._watchdog.check(state.received_wall, time.time())
            tau = checked_torque(self._torque.Eval(context), "panda.torque_commanded")
        except (StaleStateError, InvalidCommandError):
            self._loop.request_stop()
            raise
        # The controller computed tau from the state this driver reported at its last exchange.
        reported = context.get_discrete_state(self._state).get_value()
        self._loop.send(tau, reported[:N], reported[N : 2 * N])
        discrete_state.set_value(self._state, _state_vector(state))

    def _Output(self, context: Context, output: BasicVector, rows: slice) -> None:
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[rows])


def _state_vector(state: ArmState) -> np.ndarray:
    return np.concatenate([state.q, state.dq, state.tau_J, -state.tau_ext])


def make_panda_libfranka_driver(config: PandaLibfrankaDriver) -> PandaLibfrankaDriverSystem:
    """The driver with the station's panda.* port names (torque_commanded in; the measured state out)."""
    driver = PandaLibfrankaDriverSystem(config)
    driver.set_name("panda_libfranka_driver")
    return driver
