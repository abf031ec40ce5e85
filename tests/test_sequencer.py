"""The sequencer LeafSystem: ports around the pure state machine (tests/test_sequencing.py tests the
machine itself). It waits for a real measured state, perceives from the perception posture, turns
typed perception and planning errors into a failed episode and lets a programming error through."""

import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ram_drake import panda
from ram_drake.control.sequencing import SequencerConfig
from ram_drake.messages import Phase, WorldAffordance, empty_grasp_plan
from ram_drake.perception.errors import PerceptionError
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant
from ram_drake.systems.sequencer import Sequencer
from tests.doubles.systems import RaisingSource

SCENARIO = load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default")
AFFORDANCE = WorldAffordance(np.array([0.6, 0.0, 0.2]), np.array([-1.0, 0.0, 0.0]))
NO_POSTURE = SequencerConfig(perception_posture=None)


def sequencer_with_state(x: np.ndarray, config: SequencerConfig | None = None):
    sequencer = Sequencer(MakeArmControllerPlant(SCENARIO), config)
    context = sequencer.CreateDefaultContext()
    sequencer.GetInputPort("panda.state_estimated").FixValue(context, x)
    sequencer.GetInputPort("hand.state_measured").FixValue(context, [0.08, 0.0])
    sequencer.GetInputPort("hand.grasp_state").FixValue(context, [0.0])
    sequencer.GetInputPort("panda.torque_external").FixValue(context, np.zeros(7))
    sequencer.GetInputPort("affordance").FixValue(context, AbstractValue.Make(AFFORDANCE))
    plan = empty_grasp_plan()  # pre-grasp = home: a zero-length, valid joint motion
    sequencer.GetInputPort("grasp_plan").FixValue(context, AbstractValue.Make(plan))
    return sequencer, context


HOME_STATE = np.concatenate([panda.Q_HOME, np.zeros(7)])


def test_before_the_first_robot_status_it_commands_no_motion():
    # A hardware driver reports all zeros until the robot's first status: not a posture to hold.
    sequencer, context = sequencer_with_state(np.zeros(14))
    simulator = Simulator(sequencer, context)
    simulator.AdvanceTo(0.05)
    status = sequencer.GetOutputPort("status").Eval(context)
    assert status.phase == Phase.PLAN
    assert sequencer.GetOutputPort("setpoint").Eval(context).mode == "damp"
    # The first real state arrives: the sequencer takes it as its posture and moves to perceive.
    sequencer.GetInputPort("panda.state_estimated").FixValue(context, HOME_STATE)
    simulator.AdvanceTo(0.1)
    assert sequencer.GetOutputPort("status").Eval(context).phase == Phase.PERCEIVE


def test_it_perceives_from_the_perception_posture():
    sequencer, context = sequencer_with_state(HOME_STATE)
    simulator = Simulator(sequencer, context)
    simulator.AdvanceTo(0.02)
    assert sequencer.GetOutputPort("status").Eval(context).phase == Phase.PERCEIVE
    # The setpoint follows a joint motion from home towards the posture.
    setpoint = sequencer.GetOutputPort("setpoint").Eval(context)
    assert setpoint.mode == "joint" and np.linalg.norm(setpoint.q_desired - panda.Q_HOME) < 0.01
    simulator.AdvanceTo(6.0)
    status = sequencer.GetOutputPort("status").Eval(context)
    assert [name for _, name in status.history][:3] == ["plan", "perceive", "pregrasp"]
    assert status.affordance is AFFORDANCE or np.allclose(status.affordance.p_WC, AFFORDANCE.p_WC)


def test_with_a_valid_state_and_no_posture_it_plans_at_once():
    sequencer, context = sequencer_with_state(HOME_STATE, NO_POSTURE)
    Simulator(sequencer, context).AdvanceTo(0.02)
    status = sequencer.GetOutputPort("status").Eval(context)
    assert status.phase == Phase.PREGRASP and status.history[:2] == ((0.0, "plan"), (0.0, "pregrasp"))


def diagram_with_affordance_error(error: Exception):
    builder = DiagramBuilder()
    sequencer = builder.AddNamedSystem("sequencer", Sequencer(MakeArmControllerPlant(SCENARIO), NO_POSTURE))
    source = builder.AddSystem(RaisingSource("affordance", AFFORDANCE, error))
    builder.Connect(source.get_output_port(), sequencer.GetInputPort("affordance"))
    for name in (
        "panda.state_estimated",
        "hand.state_measured",
        "hand.grasp_state",
        "panda.torque_external",
        "grasp_plan",
    ):
        builder.ExportInput(sequencer.GetInputPort(name), name)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("panda.state_estimated").FixValue(context, HOME_STATE)
    diagram.GetInputPort("hand.state_measured").FixValue(context, [0.08, 0.0])
    diagram.GetInputPort("hand.grasp_state").FixValue(context, [0.0])
    diagram.GetInputPort("panda.torque_external").FixValue(context, np.zeros(7))
    diagram.GetInputPort("grasp_plan").FixValue(context, AbstractValue.Make(empty_grasp_plan()))
    return diagram, sequencer, context


def test_a_perception_error_fails_the_episode_with_its_message():
    diagram, sequencer, context = diagram_with_affordance_error(PerceptionError("the object mask is empty"))
    Simulator(diagram, context).AdvanceTo(0.05)
    status = sequencer.GetOutputPort("status").Eval(sequencer.GetMyContextFromRoot(context))
    assert status.phase == Phase.FAILED
    assert status.reason == "perception: PerceptionError: the object mask is empty"


def test_a_programming_error_is_not_a_failed_episode():
    diagram, _, context = diagram_with_affordance_error(KeyError("a bug"))
    with pytest.raises(KeyError, match="a bug"):
        Simulator(diagram, context).AdvanceTo(0.05)


def test_the_setpoint_costs_little_per_control_tick():
    sequencer, context = sequencer_with_state(HOME_STATE)
    simulator = Simulator(sequencer, context)
    simulator.AdvanceTo(0.5)  # moving to the perception posture: a trajectory sampled every tick
    port = sequencer.GetOutputPort("setpoint")
    start = time.perf_counter()
    for k in range(200):
        context.SetTime(0.5 + 1e-5 * k)  # a new time each call, so nothing is cached
        port.Eval(context)
    per_call = (time.perf_counter() - start) / 200
    assert per_call < 2e-4, f"{1e6 * per_call:.0f} us per setpoint"
