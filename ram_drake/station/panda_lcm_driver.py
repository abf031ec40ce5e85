"""The real Panda's arm over LCM (drake-franka-driver): torque commands out, joint status in."""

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
        message = lcmt_panda_command()
        message.utime = int(self._clock() * 1e6)
        message.control_mode_expected = PandaControlMode.kTorque
        message.num_joint_position = 0
        message.num_joint_velocity = 0
        torque = np.clip(self._torque.Eval(context), -panda.TAU_MAX, panda.TAU_MAX)
        message.num_joint_torque = len(torque)
        message.joint_torque = torque.tolist()
        value.set_value(message)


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
