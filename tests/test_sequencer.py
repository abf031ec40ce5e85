"""The episode sequencer on its own: it waits for a real measured state before it plans or moves."""

from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from ram_drake import panda
from ram_drake.control.grasp_planner import WorldAffordance, empty_grasp_plan
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant
from ram_drake.systems.sequencer import Phase, Sequencer

SCENARIO = load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default")


def sequencer_with_state(x: np.ndarray):
    sequencer = Sequencer(MakeArmControllerPlant(SCENARIO))
    context = sequencer.CreateDefaultContext()
    sequencer.GetInputPort("panda.state_estimated").FixValue(context, x)
    sequencer.GetInputPort("hand.state_measured").FixValue(context, [0.08, 0.0])
    sequencer.GetInputPort("hand.grasp_state").FixValue(context, [0.0])
    affordance = WorldAffordance(np.array([0.6, 0.0, 0.2]), np.array([-1.0, 0.0, 0.0]))
    sequencer.GetInputPort("affordance").FixValue(context, AbstractValue.Make(affordance))
    plan = empty_grasp_plan()  # pre-grasp = home: a zero-length, valid joint motion
    sequencer.GetInputPort("grasp_plan").FixValue(context, AbstractValue.Make(plan))
    return sequencer, context


def test_before_the_first_robot_status_it_commands_no_motion():
    # A hardware driver reports all zeros until the robot's first status: not a posture to hold.
    sequencer, context = sequencer_with_state(np.zeros(14))
    simulator = Simulator(sequencer, context)
    simulator.AdvanceTo(0.05)
    status = sequencer.GetOutputPort("status").Eval(context)
    assert status.phase == Phase.PLAN
    assert sequencer.GetOutputPort("setpoint").Eval(context).mode == "damp"
    # The first real state arrives: the sequencer takes it as its posture and starts planning.
    sequencer.GetInputPort("panda.state_estimated").FixValue(
        context, np.concatenate([panda.Q_HOME, np.zeros(7)])
    )
    simulator.AdvanceTo(0.1)
    assert sequencer.GetOutputPort("status").Eval(context).phase == Phase.PREGRASP


def test_with_a_valid_state_it_plans_at_once():
    sequencer, context = sequencer_with_state(np.concatenate([panda.Q_HOME, np.zeros(7)]))
    Simulator(sequencer, context).AdvanceTo(0.02)
    status = sequencer.GetOutputPort("status").Eval(context)
    assert status.phase == Phase.PREGRASP and status.history[:2] == ((0.0, "plan"), (0.0, "pregrasp"))
