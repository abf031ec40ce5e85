"""The Franka Hand over LCM, through a bridge speaking lcmt_schunk_wsg_command / lcmt_schunk_wsg_status.

The bridge (on the robot's computer) turns commands into franka::Gripper move/grasp calls and
publishes the hand's width; Drake's Schunk WSG message types carry exactly that: a target opening
(mm) with a force limit (N), and the measured opening, speed and force.
"""

from drake import lcmt_schunk_wsg_command, lcmt_schunk_wsg_status
from pydrake.lcm import DrakeLcmInterface
from pydrake.manipulation import SchunkWsgCommandSender, SchunkWsgStatusReceiver
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem

from ram_drake.station.hand_sim_driver import is_holding
from ram_drake.station.scenario import HandLcmDriver


class GraspStateEstimator(LeafSystem):
    """[width, width rate] and the commanded width -> 1 while holding an object, else 0."""

    def __init__(self):
        super().__init__()
        self._state = self.DeclareVectorInputPort("state_measured", 2)
        self._commanded = self.DeclareVectorInputPort("position_commanded", 1)
        self.DeclareVectorOutputPort("grasp_state", 1, self._CalcGraspState)

    def _CalcGraspState(self, context, output: BasicVector) -> None:
        width, rate = self._state.Eval(context)
        output.SetFromVector([float(is_holding(width, rate, self._commanded.Eval(context)[0]))])


def make_hand_lcm_driver(config: HandLcmDriver, lcm: DrakeLcmInterface) -> Diagram:
    """Diagram with inputs position_commanded (m), force_limit (N) and outputs state_measured
    ([width m, rate m/s]) and grasp_state (the station's hand.* ports)."""
    builder = DiagramBuilder()
    sender = builder.AddNamedSystem("command_sender", SchunkWsgCommandSender(config.default_force_limit))
    publisher = builder.AddNamedSystem(
        "command_publisher",
        LcmPublisherSystem.Make(
            config.command_channel,
            lcmt_schunk_wsg_command,
            lcm,
            publish_period=config.command_period,
            use_cpp_serializer=True,
        ),
    )
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    subscriber = builder.AddNamedSystem(
        "status_subscriber",
        LcmSubscriberSystem.Make(config.status_channel, lcmt_schunk_wsg_status, lcm, use_cpp_serializer=True),
    )
    receiver = builder.AddNamedSystem("status_receiver", SchunkWsgStatusReceiver())
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    grasp = builder.AddNamedSystem("grasp_state", GraspStateEstimator())
    builder.Connect(receiver.GetOutputPort("state"), grasp.GetInputPort("state_measured"))

    builder.ExportInput(sender.GetInputPort("position"), "position_commanded")
    builder.ConnectInput("position_commanded", grasp.GetInputPort("position_commanded"))
    builder.ExportInput(sender.GetInputPort("force_limit"), "force_limit")
    builder.ExportOutput(receiver.GetOutputPort("state"), "state_measured")
    builder.ExportOutput(grasp.get_output_port(), "grasp_state")
    diagram = builder.Build()
    diagram.set_name("hand_lcm_driver")
    return diagram
