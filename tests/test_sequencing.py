"""The episode's state machine (control/sequencing.py) transition by transition, without a simulator.

The "robot" here is a list of measurements the test makes up: where the hand is, how wide it is
open, whether it holds something. Each test steps the pure function at the configured period.
"""

from dataclasses import replace

import numpy as np
import pytest

from ram_drake import panda
from ram_drake.control.sequencing import (
    Measurements,
    PlanningError,
    SequencerConfig,
    initial_state,
    is_valid_state,
    reestimate_direction,
    step,
)
from ram_drake.messages import GraspPlan, Phase, WorldAffordance
from tests.doubles.planning import Planner

CONFIG = SequencerConfig(perception_posture=None)
DT = CONFIG.update_period
OPEN = panda.HAND_OPENING_MAX


def pose(p, R=None) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.eye(3) if R is None else R
    X[:3, 3] = p
    return X


# The hand points along +x (z_G = x_W), closing axis along y_W.
R_FORWARD = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
X_GRASP = pose([0.6, 0.0, 0.3], R_FORWARD)
X_PRE = pose([0.5, 0.0, 0.3], R_FORWARD)
Q_PRE = panda.Q_HOME + 0.02
Q_GRASP = panda.Q_HOME + 0.03


def plan(contact: str = "grasp") -> GraspPlan:
    return GraspPlan(X_PRE, X_GRASP, Q_PRE, Q_GRASP, 0.02, None, 1, contact=contact)


def affordance(contact: str = "grasp", direction=(-1.0, 0.0, 0.0)) -> WorldAffordance:
    return WorldAffordance(X_GRASP[:3, 3], np.array(direction), contact=contact)


def planner_for(
    contact: str = "grasp", error: Exception | None = None, direction=(-1.0, 0.0, 0.0)
) -> Planner:
    return Planner((affordance(contact, direction), plan(contact)), error)


def measured(t, p=(0.6, 0.0, 0.3), width=OPEN, grasp_state=0.0, q=panda.Q_HOME, valid=True) -> Measurements:
    return Measurements(t, np.asarray(q, float), pose(p, R_FORWARD), width, grasp_state, valid)


def run_until(state, phase, config, planner, measure, t, limit=20.0):
    """Step from time t until `phase` is entered (measure(t) gives the measurements); (state, t, cmd)."""
    while state.phase != phase:
        assert t < limit, f"still in {state.phase} at t = {t:.2f} s, waiting for {phase}"
        t = round(t + config.update_period, 9)
        state, cmd = step(state, measure(t), config, planner)
    return state, t, cmd


def at_contact(contact: str = "grasp", config: SequencerConfig = CONFIG, direction=(-1.0, 0.0, 0.0)):
    """(state, t, command) just after POST_CONTACT began at the grasp pose."""
    planner = planner_for(contact, direction=direction)
    state, t = initial_state(0.0, panda.Q_HOME), 0.0
    width, holding = (0.02, 1.0) if contact == "grasp" else (0.0, 0.0)
    while state.phase != Phase.POST_CONTACT:
        assert t < 20.0, f"stuck in {state.phase}"
        t = round(t + config.update_period, 9)
        closing = state.phase == Phase.CLOSE
        m = measured(t, X_GRASP[:3, 3], width if closing else OPEN, holding if closing else 0.0)
        state, cmd = step(state, m, config, planner)
    return state, t, cmd


def test_zeros_are_not_a_state_and_damping_is_all_it_commands():
    assert not is_valid_state(np.zeros(7)) and is_valid_state(panda.Q_HOME)
    planner = planner_for()
    state = initial_state(0.0, None)
    state, cmd = step(state, measured(0.01, q=np.zeros(7), valid=False), CONFIG, planner)
    assert state.phase == Phase.PLAN and cmd.arm.mode == "damp" and planner.calls == 0
    state, cmd = step(state, measured(0.02), CONFIG, planner)  # the first real state: held
    assert cmd.arm.mode == "joint" and np.allclose(cmd.arm.q, panda.Q_HOME)
    state, _ = step(state, measured(0.03), CONFIG, planner)
    assert state.phase == Phase.PREGRASP and planner.calls == 1


def test_it_moves_to_the_perception_posture_before_it_asks_for_the_affordance():
    config = SequencerConfig()  # the default perception posture
    planner = planner_for()
    state, cmd = step(initial_state(0.0, panda.Q_HOME), measured(0.0), config, planner)
    assert state.phase == Phase.PERCEIVE and planner.calls == 0
    motion = state.joint_motion
    q_end, _, _, _ = cmd.arm.sample(motion.duration)
    assert np.allclose(q_end, config.perception_posture)
    t = 0.0
    while t < motion.duration + config.settle_time - 2 * DT:
        t = round(t + DT, 9)
        state, cmd = step(state, measured(t), config, planner)
    assert state.phase == Phase.PERCEIVE and planner.calls == 0  # still moving or settling
    state, t, cmd = run_until(state, Phase.PREGRASP, config, planner, measured, t)
    assert planner.calls == 1
    # The pre-grasp motion starts where the perception posture was commanded: no jump.
    q_start, _, _, _ = cmd.arm.sample(t)
    assert np.allclose(q_start, config.perception_posture)
    # Already at the posture: no motion, the planner is asked at once.
    state, _ = step(
        initial_state(0.0, np.array(config.perception_posture)), measured(0.0), config, planner_for()
    )
    assert state.phase == Phase.PREGRASP


def test_a_planning_failure_ends_the_episode_with_its_reason_and_a_bug_propagates():
    failure = PlanningError("GraspPlanningError: no grasp near the contact", affordance())
    state, cmd = step(initial_state(0.0, panda.Q_HOME), measured(0.0), CONFIG, planner_for(error=failure))
    assert state.phase == Phase.FAILED and "no grasp near" in state.reason
    assert state.affordance is not None and cmd.arm.mode == "joint"  # holds where it stands
    with pytest.raises(ZeroDivisionError):
        step(initial_state(0.0, panda.Q_HOME), measured(0.0), CONFIG, planner_for(error=ZeroDivisionError()))


def test_pregrasp_then_approach_then_close():
    planner = planner_for()
    state, cmd = step(initial_state(0.0, panda.Q_HOME), measured(0.0), CONFIG, planner)
    assert state.phase == Phase.PREGRASP and cmd.arm.mode == "joint" and not cmd.hand_closed
    q_end, dq, _, _ = cmd.arm.sample(state.joint_motion.duration)
    assert np.allclose(q_end, Q_PRE) and np.allclose(dq, 0.0)
    state, t, cmd = run_until(state, Phase.APPROACH, CONFIG, planner, measured, 0.0)
    assert t >= state.history[-2][0] + CONFIG.settle_time
    # A straight line from the pre-grasp to the grasp pose, the hand open.
    _, _, X_start, _ = cmd.arm.sample(t)
    _, _, X_end, V_end = cmd.arm.sample(t + state.line.duration)
    assert np.allclose(X_start, X_PRE) and np.allclose(X_end, X_GRASP) and np.allclose(V_end, 0.0)
    assert not cmd.hand_closed
    state, t, cmd = run_until(state, Phase.CLOSE, CONFIG, planner, measured, t)
    assert cmd.hand_closed and cmd.hand_width == 0.0 and cmd.grip_force == CONFIG.grip_force
    assert cmd.arm.mode == "cartesian" and np.allclose(cmd.arm.X_WG, X_GRASP)
    assert planner.calls == 1


def test_a_plan_with_a_via_posture_passes_through_it_at_rest_on_its_way_to_the_pregrasp():
    q_via = panda.Q_HOME + np.array([0.3, -0.2, 0.0, 0.2, 0.0, -0.1, 0.0])
    planner = Planner((affordance(), replace(plan(), q_via=q_via)))
    state, cmd = step(initial_state(0.0, panda.Q_HOME), measured(0.0), CONFIG, planner)
    assert state.phase == Phase.PREGRASP
    times = np.linspace(0.0, state.joint_motion.duration, 400)
    samples = [cmd.arm.sample(t) for t in times]
    q_path = np.array([q for q, _, _, _ in samples])
    at_via = np.argmin(np.linalg.norm(q_path - q_via, axis=1))
    assert np.allclose(q_path[at_via], q_via, atol=1e-3) and np.allclose(samples[at_via][1], 0.0, atol=0.02)
    assert np.allclose(q_path[-1], Q_PRE) and 0 < at_via < len(times) - 1
    # Each leg is the straight joint line the planner checked against the scene.
    for start, end, legs in ((panda.Q_HOME, q_via, q_path[:at_via]), (q_via, Q_PRE, q_path[at_via:])):
        along = (legs - start) @ (end - start) / ((end - start) @ (end - start))
        assert np.abs(legs - (start + along[:, None] * (end - start))).max() < 1e-3


def test_the_largest_torque_on_the_way_to_the_grasp_is_kept_and_contact_after_it_is_not():
    # The arm may sweep through the object on its way (the oracle's joint motions knocked drawers
    # open with 50-150 Nm): the status reports it; the post-contact motion's forces are not counted.
    planner = planner_for()
    bump = {Phase.PREGRASP: 30.0, Phase.APPROACH: 4.0, Phase.CLOSE: 50.0}
    state, t = initial_state(0.0, panda.Q_HOME), 0.0
    while state.phase != Phase.POST_CONTACT:
        t = round(t + CONFIG.update_period, 9)
        closing = state.phase == Phase.CLOSE
        m = replace(
            measured(t, X_GRASP[:3, 3], 0.02 if closing else OPEN, 1.0 if closing else 0.0),
            external_torque=bump.get(state.phase, 0.0),
        )
        state, _ = step(state, m, CONFIG, planner)
    assert state.approach_torque == 30.0
    assert state.status().details["approach_torque_nm"] == 30.0
    assert "approach_torque_nm" not in initial_state(0.0, panda.Q_HOME).status().details  # no plan yet


def test_close_detects_a_grasp_or_a_miss():
    planner = planner_for()
    state, t, _ = run_until(initial_state(0.0, panda.Q_HOME), Phase.CLOSE, CONFIG, planner, measured, 0.0)
    t_close = t
    holding = replace(state)  # the same state, two futures
    # Holding something: post-contact motion once the fingers had close_min_time.
    state, t, _ = run_until(
        holding, Phase.POST_CONTACT, CONFIG, planner, lambda t: measured(t, width=0.02, grasp_state=1.0), t
    )
    assert t - t_close >= CONFIG.close_min_time - 1e-9 and t - t_close < CONFIG.close_min_time + 2 * DT
    # Nothing between the fingers: the grasp missed once close_timeout passed.
    state, t, cmd = run_until(
        holding, Phase.FAILED, CONFIG, planner, lambda t: measured(t, width=0.0, grasp_state=0.0), t_close
    )
    assert "grasp missed" in state.reason and t - t_close >= CONFIG.close_timeout - 1e-9


def test_a_push_closes_the_fingers_and_goes_on_without_holding_anything():
    state, t, cmd = at_contact("push")
    assert state.phase == Phase.POST_CONTACT and cmd.hand_closed
    # Fingers shut on nothing do not fail a push (they do a grasp: test_lost_grasp...).
    state, cmd = step(
        state, measured(t + DT, X_GRASP[:3, 3] + [-0.001, 0, 0], width=0.0), CONFIG, planner_for()
    )
    assert state.phase == Phase.POST_CONTACT


def test_post_contact_progress_along_the_direction_until_the_distance_is_done():
    config = replace(CONFIG, post_contact_distance=0.05)
    state, t, cmd = at_contact("grasp", config)
    p0 = X_GRASP[:3, 3]
    # The setpoint leads the hand along the direction (-x), stiff along it and soft across it.
    assert np.allclose(cmd.arm.X_WG[:3, 3], p0 + config.lead * np.array([-1.0, 0, 0]))
    K = cmd.arm.gains.stiffness[3:, 3:]
    assert np.isclose(K[0, 0], config.stiffness_along) and np.isclose(K[1, 1], config.stiffness_across)
    p = p0.copy()
    while state.phase == Phase.POST_CONTACT:
        t = round(t + DT, 9)
        p = p + [-0.002, 0.001, 0.0]  # 2 mm along the direction per step, 1 mm across
        state, cmd = step(state, measured(t, p, width=0.02, grasp_state=1.0), config, planner_for())
    assert state.phase == Phase.RELEASE and state.reason == ""
    # Only the motion along the direction counts as progress.
    assert 0.05 <= state.post_contact.travelled < 0.05 + 0.003
    assert state.status().details["post_contact_travel_m"] == state.post_contact.travelled
    # A pickup keeps holding: DONE with the hand closed instead of RELEASE.
    config = replace(config, release_after=False)
    state, t, _ = at_contact("grasp", config)
    state, t, cmd = run_until(
        state, Phase.DONE, config, planner_for(), lambda t: measured(t, p0 + [-0.2 * t, 0, 0], 0.02, 1.0), t
    )
    assert cmd.hand_closed and state.reason == ""


def test_a_stall_ends_the_post_contact_motion():
    state, t, _ = at_contact()
    t0 = t
    p = X_GRASP[:3, 3] + [-0.003, 0.0, 0.0]  # moves 3 mm once, then never again (less than stall_distance)
    state, t, cmd = run_until(
        state, Phase.RELEASE, CONFIG, planner_for(), lambda t: measured(t, p, 0.02, 1.0), t
    )
    assert "stalled after 0.003 m" in state.reason
    assert abs((t - t0) - CONFIG.stall_time) <= DT + 1e-9
    assert not cmd.hand_closed and cmd.arm.mode == "cartesian"  # the hand opens where it stopped


def test_a_stalled_hand_is_pulled_harder_until_it_moves_again():
    config = replace(CONFIG, stalled_lead_rate=0.05, max_lead=0.08)
    state, t, cmd = at_contact("grasp", config)
    p0 = X_GRASP[:3, 3]

    def lead_of(cmd, p):  # the setpoint's lead over the hand along the direction (-x)
        return float((p - cmd.arm.X_WG[:3, 3])[0])

    # The hand does not move: the lead grows at the rate, then stays at max_lead.
    leads = []
    for _ in range(100):  # 1 s
        t = round(t + DT, 9)
        state, cmd = step(state, measured(t, p0, 0.02, 1.0), config, planner_for())
        leads.append(lead_of(cmd, p0))
    assert leads[0] == pytest.approx(config.lead + config.stalled_lead_rate * DT, abs=1e-6)
    assert leads[39] == pytest.approx(config.lead + config.stalled_lead_rate * 0.4, abs=1e-6)
    assert max(leads) == pytest.approx(config.max_lead) and leads[-1] == pytest.approx(config.max_lead)
    # Progress (stall_distance along the direction) brings the lead back to `lead`.
    p = p0 + [-config.stall_distance, 0.0, 0.0]
    t = round(t + DT, 9)
    state, cmd = step(state, measured(t, p, 0.02, 1.0), config, planner_for())
    assert state.phase == Phase.POST_CONTACT and lead_of(cmd, p) == pytest.approx(config.lead)
    # A grasp that slips under a raised lead (an end stop) ends the motion as a stall: release.
    for _ in range(20):
        t = round(t + DT, 9)
        state, cmd = step(state, measured(t, p, 0.02, 1.0), config, planner_for())
    t = round(t + DT, 9)
    state, cmd = step(state, measured(t, p, width=0.001, grasp_state=0.0), config, planner_for())
    assert state.phase == Phase.RELEASE and "stalled after" in state.reason and "slipped" in state.reason
    # A fixed lead (the default, rate 0) never grows.
    state, t, _ = at_contact()
    for _ in range(50):
        t = round(t + DT, 9)
        state, cmd = step(state, measured(t, p0, 0.02, 1.0), CONFIG, planner_for())
    assert lead_of(cmd, p0) == pytest.approx(CONFIG.lead)


def test_a_lost_grasp_fails_the_episode():
    state, t, _ = at_contact()
    state, cmd = step(
        state, measured(t + DT, X_GRASP[:3, 3], width=0.001, grasp_state=0.0), CONFIG, planner_for()
    )
    assert state.phase == Phase.FAILED and state.reason.startswith("lost the grasp after")


def test_release_then_retreat_along_the_approach_axis():
    state, t, _ = at_contact()
    p = X_GRASP[:3, 3]
    state, t, cmd = run_until(
        state, Phase.RELEASE, CONFIG, planner_for(), lambda t: measured(t, p, 0.02, 1.0), t
    )
    t_release = t
    # The hand must open (or release_timeout pass) before the arm backs off.
    state, t, cmd = run_until(
        state, Phase.RETREAT, CONFIG, planner_for(), lambda t: measured(t, p, OPEN, 0.0), t
    )
    assert abs(t - t_release - CONFIG.release_min_time) <= DT + 1e-9
    _, _, X_end, _ = cmd.arm.sample(t + state.line.duration)
    back = -X_GRASP[:3, 2] * CONFIG.retreat_distance
    assert np.allclose(X_end[:3, 3], p + back, atol=1e-9) and not cmd.hand_closed
    state, t, cmd = run_until(
        state, Phase.DONE, CONFIG, planner_for(), lambda t: measured(t, p, OPEN, 0.0), t
    )
    assert np.allclose(cmd.arm.X_WG[:3, 3], p + back) and state.finished
    names = [name for _, name in state.history]
    assert names == ["plan", "pregrasp", "approach", "close", "post_contact", "release", "retreat", "done"]


def test_the_direction_follows_the_motion_but_never_reverses():
    d = np.array([1.0, 0.0, 0.0])
    turned = np.array([np.cos(0.05), np.sin(0.05), 0.0])  # 2.9 deg off, within 1 cm / min_turn_radius
    assert np.allclose(reestimate_direction(d, 0.01 * turned, CONFIG), turned)
    assert np.allclose(reestimate_direction(d, -0.01 * d, CONFIG), d)  # a reversal is not taken
    sharp = np.array([np.cos(1.0), np.sin(1.0), 0.0])  # 57 deg: more than max_direction_change
    assert np.allclose(reestimate_direction(d, 0.01 * sharp, CONFIG), d)
    assert np.allclose(reestimate_direction(d, 0.001 * turned, CONFIG), d)  # too little motion


def test_the_hand_follows_a_door_arc_turning_the_wrist_within_its_step():
    """A door hinged 0.3 m to the hand's side turns the hand's path; the direction and the wrist follow."""
    state, t, _ = at_contact()
    hinge = X_GRASP[:3, 3] + [0.0, 0.3, 0.0]
    radius = 0.3
    yaws = []
    for k in range(1, 150):
        t = round(t + DT, 9)
        angle = 0.004 * k  # rad the door has opened, swinging the handle towards -x
        p = hinge + radius * np.array([-np.sin(angle), -np.cos(angle), 0.0])
        state, cmd = step(state, measured(t, p, 0.02, 1.0), CONFIG, planner_for())
        yaws.append(state.post_contact.yaw)
    tangent = np.array([-np.cos(angle), np.sin(angle), 0.0])
    direction = state.post_contact.direction_W
    assert np.degrees(np.arccos(direction @ tangent)) < 3.0  # within one window's turn
    assert np.all(np.abs(np.diff(yaws)) <= CONFIG.max_wrist_step + 1e-12)
    # The wrist turned with the heading: the setpoint's approach axis lies along the new direction.
    approach = cmd.arm.X_WG[:3, 2]
    assert np.degrees(np.arccos(approach @ -direction)) < 5.0


def test_a_push_keeps_its_direction_and_speed_until_it_touches():
    config = replace(CONFIG, max_speed=0.1, contact_torque=1.0)
    state, t, cmd = at_contact("push", config)
    d = np.array([-1.0, 0.0, 0.0])
    p0 = X_GRASP[:3, 3]
    # The setpoint starts at the hand and advances at max_speed: 1 mm per 10 ms step.
    assert np.allclose(cmd.arm.X_WG[:3, 3], p0)
    p = p0.copy()
    for _ in range(10):  # in free space the hand drifts sideways: not a reason to turn
        t = round(t + DT, 9)
        p = p + [-0.001, 0.002, 0.0]
        state, cmd = step(state, measured(t, p, 0.0, 0.0), config, planner_for())
    assert np.allclose(state.post_contact.direction_W, d)
    ahead = (cmd.arm.X_WG[:3, 3] - p) @ d
    assert ahead < config.lead and np.isclose((cmd.arm.X_WG[:3, 3] - p0) @ d, 10 * 0.001)
    # Touching: the setpoint leads by `lead` at once, and the motion now turns the direction.
    t = round(t + DT, 9)
    p = p + [-0.002, 0.0, 0.0]
    touch = replace(measured(t, p, 0.0, 0.0), external_torque=2.0)
    state, cmd = step(state, touch, config, planner_for())
    assert np.isclose((cmd.arm.X_WG[:3, 3] - p) @ d, config.lead)
    turned = np.array([-np.cos(0.1), -np.sin(0.1), 0.0])
    for _ in range(6):
        t = round(t + DT, 9)
        p = p + 0.003 * turned
        state, cmd = step(state, measured(t, p, 0.0, 0.0), config, planner_for())
    assert np.allclose(state.post_contact.direction_W, turned)


def test_a_turn_is_bounded_by_the_progress_over_the_turn_radius():
    d = np.array([1.0, 0.0, 0.0])
    config = replace(CONFIG, min_turn_radius=0.1)
    motion = 0.005 * np.array([np.cos(0.5), np.sin(0.5), 0.0])  # 29 deg off, 4.4 mm of progress
    turned = reestimate_direction(d, motion, config)
    assert np.isclose(np.arctan2(turned[1], turned[0]), 0.005 * np.cos(0.5) / 0.1)
    assert np.isclose(np.linalg.norm(turned), 1.0)


def test_turning_about_the_vertical_keeps_a_push_level():
    """A door on a vertical hinge moves the pushed point horizontally: a hand climbing the door is
    not a turn, and the line keeps its height."""
    config = replace(CONFIG, turn_about_vertical=True, max_speed=np.inf)
    state, t, _ = at_contact("push", config)
    p = X_GRASP[:3, 3].copy()
    state, _ = step(state, replace(measured(t + DT, p, 0.0), external_torque=5.0), config, planner_for())
    t += DT
    climb = np.array([-np.cos(0.2), -np.sin(0.2), 0.3])  # turning 11 deg while climbing
    for _ in range(12):
        t = round(t + DT, 9)
        p = p + 0.002 * climb
        state, cmd = step(state, measured(t, p, 0.0), config, planner_for())
    d = state.post_contact.direction_W
    assert abs(d[2]) < 1e-12 and np.degrees(np.arctan2(-d[1], -d[0])) > 5.0
    assert np.isclose(cmd.arm.X_WG[2, 3], X_GRASP[2, 3])  # the setpoint stays at the push height


def test_a_lift_keeps_its_direction_when_the_hand_swings_off_it():
    """A lifted object is free: the hand swinging sideways under its weight is not a turn (with
    re-estimation it bent the lift towards the swing)."""
    up = (0.0, 0.0, 1.0)
    for reestimate in (True, False):
        config = replace(CONFIG, reestimate_direction=reestimate)
        state, t, _ = at_contact(config=config, direction=up)
        p = X_GRASP[:3, 3].copy()
        swing = np.array([np.sin(0.5), 0.0, np.cos(0.5)])  # 29 deg off the vertical
        for _ in range(30):
            t = round(t + DT, 9)
            p = p + 0.003 * swing
            state, cmd = step(state, measured(t, p, 0.02, 1.0), config, planner_for(direction=up))
        turned = state.post_contact.direction_W @ up < 0.99
        assert turned == reestimate
    assert np.allclose(cmd.arm.X_WG[:3, 3][:2], X_GRASP[:3, 3][:2])  # the line stays vertical


def test_a_push_that_lost_the_surface_keeps_its_direction():
    """Only windows in which the arm feels the surface turn a push: a hand moving off sideways
    without touching anything (a drawer run on ahead, a fingertip off its edge) is not a turn."""
    config = replace(CONFIG, max_speed=np.inf, contact_torque=1.0)
    d = np.array([-1.0, 0.0, 0.0])
    turned = np.array([-np.cos(0.1), -np.sin(0.1), 0.0])
    for torque, turns in ((0.0, False), (2.0, True)):
        state, t, _ = at_contact("push", config)
        p = X_GRASP[:3, 3].copy()
        state, _ = step(state, replace(measured(t + DT, p, 0.0), external_torque=2.0), config, planner_for())
        t += DT
        for _ in range(5):  # the first window after the touch: the hand pushes straight on
            t = round(t + DT, 9)
            p = p + 0.003 * d
            state, _ = step(state, replace(measured(t, p, 0.0), external_torque=2.0), config, planner_for())
        assert np.allclose(state.post_contact.direction_W, d)
        for _ in range(10):  # the next two: it moves off the line, feeling the surface or not
            t = round(t + DT, 9)
            p = p + 0.003 * turned
            state, _ = step(
                state, replace(measured(t, p, 0.0), external_torque=torque), config, planner_for()
            )
        assert (not np.allclose(state.post_contact.direction_W, d)) == turns
