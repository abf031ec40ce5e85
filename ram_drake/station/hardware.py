"""The hardware station: the real Panda, Franka Hand and cameras, with the sim station's ports.

Perception and control cannot tell the two apart: inputs panda.torque_commanded,
hand.position_commanded, hand.force_limit; outputs panda.position_measured, panda.velocity_estimated,
panda.state_estimated, panda.torque_measured, panda.torque_external, hand.state_measured,
hand.grasp_state and, per camera NAME, NAME.rgb_image, NAME.depth_image and NAME.label_image, decoded
from lcmt_image_array messages on DRAKE_RGBD_CAMERA_IMAGES_NAME (the channel Drake's own camera
publishers use; a RealSense bridge publishes there too; the label image stays empty unless a
segmentation bridge fills it). Camera intrinsics and extrinsics come from the scenario (calibration).
There is no plant.body_poses: no ground truth exists on hardware.

The arm and the hand each have a driver chosen by the scenario's config type: drake-franka-driver
over LCM (!PandaLcmDriver, !HandLcmDriver) or libfranka (!PandaLibfrankaDriver,
!FrankaHandLibfrankaDriver). libfranka drivers connect when the simulator initialises; call
close_hardware_drivers(station) when done (a Robot left open blocks the robot's next client).

Run it in real time: set simulator_config.target_realtime_rate: 1.0 in the hardware scenario, and
call pace_in_real_time(simulator) so that a diagram that fell behind the wall clock (it planned, or
the computer was busy) does not race to catch up.
"""

import time
import weakref
from collections.abc import Callable

from drake import lcmt_image_array
from pydrake.lcm import DrakeLcmInterface
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus, System
from pydrake.systems.lcm import ApplyLcmBusConfig, LcmBuses, LcmSubscriberSystem
from pydrake.systems.sensors import LcmImageArrayToImages

from ram_drake.station.hand_lcm_driver import make_hand_lcm_driver
from ram_drake.station.hand_libfranka_driver import make_hand_libfranka_driver
from ram_drake.station.panda_lcm_driver import make_panda_lcm_driver
from ram_drake.station.panda_libfranka_driver import make_panda_libfranka_driver
from ram_drake.station.scenario import (
    FrankaHandLibfrankaDriver,
    HandLcmDriver,
    PandaLcmDriver,
    PandaLibfrankaDriver,
    Scenario,
    ScenarioError,
)

ARM_OUTPUTS = (
    "position_measured",
    "velocity_estimated",
    "state_estimated",
    "torque_measured",
    "torque_external",
)


def camera_channel(name: str) -> str:
    return f"DRAKE_RGBD_CAMERA_IMAGES_{name}"


def _lcm_arm(config: PandaLcmDriver, buses: LcmBuses) -> System:
    return make_panda_lcm_driver(config, _bus(buses, "arm", config.lcm_bus))


def _libfranka_arm(config: PandaLibfrankaDriver, buses: LcmBuses) -> System:
    return make_panda_libfranka_driver(config)


def _lcm_hand(config: HandLcmDriver, buses: LcmBuses) -> System:
    return make_hand_lcm_driver(config, _bus(buses, "hand", config.lcm_bus))


def _libfranka_hand(config: FrankaHandLibfrankaDriver, buses: LcmBuses) -> System:
    return make_hand_libfranka_driver(config)


# Real drivers by config type; each system has the station's port names (without the instance prefix).
ARM_DRIVERS: dict[type, Callable[..., System]] = {
    PandaLcmDriver: _lcm_arm,
    PandaLibfrankaDriver: _libfranka_arm,
}
HAND_DRIVERS: dict[type, Callable[..., System]] = {
    HandLcmDriver: _lcm_hand,
    FrankaHandLibfrankaDriver: _libfranka_hand,
}
ARM_DRIVER = "panda.driver"
HAND_DRIVER = "hand.driver"


def MakeHardwareStation(scenario: Scenario) -> Diagram:
    """Build the hardware station from a scenario whose arm and hand drivers are real ones."""
    arm_factory = ARM_DRIVERS.get(type(scenario.arm))
    hand_factory = HAND_DRIVERS.get(type(scenario.hand))
    if arm_factory is None or hand_factory is None:
        raise ScenarioError(
            "the hardware station needs a real arm driver (!PandaLcmDriver, !PandaLibfrankaDriver) and a "
            "real hand driver (!HandLcmDriver, !FrankaHandLibfrankaDriver) "
            f"(got {type(scenario.arm).__name__} and {type(scenario.hand).__name__})"
        )
    builder = DiagramBuilder()
    buses = ApplyLcmBusConfig(scenario.lcm_buses, builder)
    arm = builder.AddNamedSystem(ARM_DRIVER, arm_factory(scenario.arm, buses))
    builder.ExportInput(arm.GetInputPort("torque_commanded"), "panda.torque_commanded")
    for name in ARM_OUTPUTS:
        builder.ExportOutput(arm.GetOutputPort(name), f"panda.{name}")
    hand = builder.AddNamedSystem(HAND_DRIVER, hand_factory(scenario.hand, buses))
    for name in ("position_commanded", "force_limit"):
        builder.ExportInput(hand.GetInputPort(name), f"hand.{name}")
    for name in ("state_measured", "grasp_state"):
        builder.ExportOutput(hand.GetOutputPort(name), f"hand.{name}")
    for name, config in scenario.cameras.items():
        lcm = _bus(buses, f"camera {name}", config.lcm_bus)
        subscriber = builder.AddNamedSystem(
            f"{name}.subscriber",
            LcmSubscriberSystem.Make(camera_channel(name), lcmt_image_array, lcm, use_cpp_serializer=True),
        )
        decoder = builder.AddNamedSystem(f"{name}.decoder", LcmImageArrayToImages())
        builder.Connect(subscriber.get_output_port(), decoder.image_array_t_input_port())
        builder.ExportOutput(decoder.color_image_output_port(), f"{name}.rgb_image")
        builder.ExportOutput(decoder.depth_image_output_port(), f"{name}.depth_image")
        builder.ExportOutput(decoder.label_image_output_port(), f"{name}.label_image")
    diagram = builder.Build()
    diagram.set_name("hardware_station")
    return diagram


def close_hardware_drivers(station: Diagram) -> None:
    """Close the station's connections to the robot (libfranka drivers hold one); safe to repeat."""
    for name in (ARM_DRIVER, HAND_DRIVER):
        if station.HasSubsystemNamed(name):
            close = getattr(station.GetSubsystemByName(name), "close", None)
            if close is not None:
                close()


def pace_in_real_time(simulator: Simulator, max_lag: float = 0.05) -> None:
    """Keep `simulator` at its target real-time rate without catch-up bursts.

    Drake's Simulator paces against the wall clock from its start: once the diagram has fallen behind
    (a stall while it planned, a busy computer), it runs flat out until it has caught up. On a robot
    that replays the stall's worth of setpoints in a burst, faster than the motions were planned.
    Here, whenever the diagram is more than max_lag (s) behind, its pacing restarts from now: a stall
    delays what follows instead of compressing it. Installed as the simulator's monitor, after any
    monitor already set (set others first). Call it before Initialize().
    """
    previous = simulator.get_monitor()
    rate = simulator.get_target_realtime_rate()
    if rate <= 0:
        raise ScenarioError("pace_in_real_time needs a target real-time rate (simulator_config)")
    start: list[float] = []  # (wall s, sim s) the pacing counts from
    paced = weakref.ref(simulator)  # the monitor must not keep its simulator alive (a cycle)

    def monitor(context: Context) -> EventStatus:
        now, t = time.monotonic(), context.get_time()
        if not start or (now - start[0]) - (t - start[1]) / rate > max_lag:
            paced().ResetStatistics()
            start[:] = [now, t]
        return previous(context) if previous is not None else EventStatus.DidNothing()

    simulator.set_monitor(monitor)


def _bus(buses: LcmBuses, what: str, name: str) -> DrakeLcmInterface:
    try:
        return buses.Find(what, name)
    except RuntimeError:
        raise ScenarioError(
            f"{what}: no LCM bus named {name!r} in lcm_buses ({buses.GetAllBusNames()})"
        ) from None
