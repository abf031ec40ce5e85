"""The real Panda's arm over LCM (drake-franka-driver): torque commands out, joint status in.

Safety as in the libfranka driver (ram_drake.station.safety): commands that are not finite are never
published, commands are clipped to tau_max, and a watchdog stops the arm (publishes zero torque:
the robot's gravity compensation only) and ends the run with StaleStateError when no new status has
arrived for state_timeout of wall-clock time.
"""

import time

import numpy as np
from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcmInterface
from pydrake.manipulation import PandaControlMode, PandaStatusReceiver
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Gain, Multiplexer

from ram_drake import panda
from ram_drake.station.safety import StaleStateError, StateWatchdog, checked_torque
from ram_drake.station.scenario import PandaLcmDriver


class PandaTorqueCommandSender(LeafSystem):
    """Joint torques (7, Nm) -> lcmt_panda_command in torque mode, stamped with wall-clock time.

    drake-franka-driver compares a command's utime with its own wall clock and drops commands older
    than 0.1 s, so the stamp is the wall clock in microseconds, not the simulator's time.
    """

    def __init__(self, clock=time.time):
        super().__init__()
        self._clock = clock
        self._torque = self.DeclareVectorInputPort("torque", panda.NUM_JOINTS)
        self.DeclareAbstractOutputPort(
            "lcmt_panda_command", lambda: AbstractValue.Make(lcmt_panda_command()), self._CalcCommand
        )

    def _CalcCommand(self, context, value: AbstractValue) -> None:
        torque = checked_torque(self._torque.Eval(context), "panda.torque_commanded")  # NaN: raises
        value.set_value(torque_command(np.clip(torque, -panda.TAU_MAX, panda.TAU_MAX), self._clock()))


def torque_command(torque: np.ndarray, wall: float) -> lcmt_panda_command:
    """An lcmt_panda_command in torque mode (Nm), stamped with wall-clock microseconds."""
    message = lcmt_panda_command()
    message.utime = int(wall * 1e6)
    message.control_mode_expected = PandaControlMode.kTorque
    message.num_joint_position = 0
    message.num_joint_velocity = 0
    message.num_joint_torque = len(torque)
    message.joint_torque = list(map(float, torque))
    return message


class StatusWatchdog(LeafSystem):
    """Stops the arm when no new lcmt_panda_status has arrived for `limit` seconds of wall clock.

    A status counts as new when its measured positions, velocities or torques differ from the last
    one seen (a live robot's sensors never repeat exactly; all zeros: none yet). On a trip it
    publishes a zero-torque command (the robot then only compensates gravity; with no further
    commands drake-franka-driver holds the arm after 0.1 s) and raises StaleStateError.
    """

    def __init__(
        self, limit: float, period: float, lcm: DrakeLcmInterface, command_channel: str, clock=time.time
    ):
        super().__init__()
        self._watchdog = StateWatchdog(limit, "the Panda's status (LCM)")
        self._lcm, self._channel, self._clock = lcm, command_channel, clock
        self._measured = self.DeclareVectorInputPort("measured", 3 * panda.NUM_JOINTS)
        # (signature of the last status, wall time it arrived); no status yet: since initialisation.
        self._seen = self.DeclareAbstractState(AbstractValue.Make((None, 0.0)))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Start)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Check)

    def _Start(self, context, state) -> None:
        state.get_mutable_abstract_state(self._seen).set_value((None, self._clock()))

    def _Check(self, context, state) -> None:
        signature = tuple(self._measured.Eval(context))
        seen, arrived = context.get_abstract_state(self._seen).get_value()
        now = self._clock()
        if signature != seen and any(signature):
            state.get_mutable_abstract_state(self._seen).set_value((signature, now))
            return
        try:
            self._watchdog.check(arrived, now)
        except StaleStateError:
            self._lcm.Publish(self._channel, torque_command(np.zeros(panda.NUM_JOINTS), now).encode())
            raise


def make_panda_lcm_driver(config: PandaLcmDriver, lcm: DrakeLcmInterface) -> Diagram:
    """Diagram with input `torque_commanded` and outputs position_measured, velocity_estimated,
    state_estimated, torque_measured, torque_external (the station's panda.* ports)."""
    builder = DiagramBuilder()
    subscriber = builder.AddNamedSystem(
        "status_subscriber",
        LcmSubscriberSystem.Make(config.status_channel, lcmt_panda_status, lcm, use_cpp_serializer=True),
    )
    receiver = builder.AddNamedSystem("status_receiver", PandaStatusReceiver(panda.NUM_JOINTS))
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    watchdog = builder.AddNamedSystem(
        "watchdog", StatusWatchdog(config.state_timeout, config.command_period, lcm, config.command_channel)
    )
    measured = builder.AddNamedSystem("measured", Multiplexer([panda.NUM_JOINTS] * 3))
    for i, name in enumerate(("position_measured", "velocity_measured", "torque_measured")):
        builder.Connect(receiver.GetOutputPort(name), measured.get_input_port(i))
    builder.Connect(measured.get_output_port(), watchdog.get_input_port())
    state = builder.AddNamedSystem("state", Multiplexer([panda.NUM_JOINTS, panda.NUM_JOINTS]))
    builder.Connect(receiver.GetOutputPort("position_measured"), state.get_input_port(0))
    builder.Connect(receiver.GetOutputPort("velocity_measured"), state.get_input_port(1))
    # The Panda reports external torques with the opposite sign to Drake's generalized contact forces.
    external = builder.AddNamedSystem("external_torque_sign", Gain(-1.0, panda.NUM_JOINTS))
    builder.Connect(receiver.GetOutputPort("torque_external"), external.get_input_port())

    sender = builder.AddNamedSystem("command_sender", PandaTorqueCommandSender())
    publisher = builder.AddNamedSystem(
        "command_publisher",
        LcmPublisherSystem.Make(
            config.command_channel, lcmt_panda_command, lcm, publish_period=config.command_period
        ),
    )
    builder.Connect(sender.get_output_port(), publisher.get_input_port())

    builder.ExportInput(sender.get_input_port(), "torque_commanded")
    builder.ExportOutput(receiver.GetOutputPort("position_measured"), "position_measured")
    builder.ExportOutput(receiver.GetOutputPort("velocity_measured"), "velocity_estimated")
    builder.ExportOutput(state.get_output_port(), "state_estimated")
    builder.ExportOutput(receiver.GetOutputPort("torque_measured"), "torque_measured")
    builder.ExportOutput(external.get_output_port(), "torque_external")
    diagram = builder.Build()
    diagram.set_name("panda_lcm_driver")
    return diagram
