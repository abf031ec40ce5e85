"""The simulated station: its ports, holding pose under gravity, cameras, and no stray sockets."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from ram_drake import panda
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeStation

DEFAULT_FILE = Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml"
CAMERA_TEXT = "{cameras: {camera0: {width: 320, height: 240}}}"

REQUIRED_INPUTS = ["panda.torque_commanded", "hand.position_commanded", "hand.force_limit"]
REQUIRED_OUTPUTS = [
    "panda.position_measured",
    "panda.velocity_estimated",
    "panda.state_estimated",
    "panda.torque_measured",
    "panda.torque_external",
    "hand.state_measured",
    "camera0.rgb_image",
    "camera0.depth_image",
    "camera0.label_image",
]


@pytest.fixture(scope="module")
def station():
    return MakeStation(load_scenario(DEFAULT_FILE, "Default", CAMERA_TEXT))


def fixed_context(station, torque=None, width=panda.HAND_OPENING_MAX):
    context = station.CreateDefaultContext()
    station.GetInputPort("panda.torque_commanded").FixValue(
        context, np.zeros(7) if torque is None else torque
    )
    station.GetInputPort("hand.position_commanded").FixValue(context, [width])
    station.GetInputPort("hand.force_limit").FixValue(context, [20.0])
    return context


def test_station_has_the_named_ports(station):
    inputs = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert set(REQUIRED_INPUTS) <= inputs
    assert set(REQUIRED_OUTPUTS) <= outputs
    assert station.GetOutputPort("panda.state_estimated").size() == 14
    assert station.HasSubsystemNamed("plant") and station.HasSubsystemNamed("panda.driver")


def test_home_pose_holds_under_gravity_for_two_seconds(station):
    context = fixed_context(station)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    tcp = plant.GetFrameByName("panda_tcp")
    p_start = tcp.CalcPoseInWorld(plant_context).translation()
    q_start = station.GetOutputPort("panda.position_measured").Eval(context).copy()
    assert q_start == pytest.approx(panda.Q_HOME, abs=1e-6)
    Simulator(station, context).AdvanceTo(2.0)
    drift = np.linalg.norm(tcp.CalcPoseInWorld(plant_context).translation() - p_start)
    assert drift < 1e-3
    # The driver really is carrying the arm: the shoulder and elbow need large holding torques.
    tau = station.GetOutputPort("panda.torque_measured").Eval(context)
    assert abs(tau[3]) > 10  # the elbow holds the forearm and hand
    assert station.GetOutputPort("hand.state_measured").Eval(context)[0] == pytest.approx(0.08, abs=1e-3)


def test_without_gravity_compensation_the_arm_falls():
    station = MakeStation(
        load_scenario(DEFAULT_FILE, "Default", "{arm: {gravity_compensation: false}, cameras: {}}")
    )
    context = fixed_context(station)
    Simulator(station, context).AdvanceTo(0.3)
    q = station.GetOutputPort("panda.position_measured").Eval(context)
    assert np.abs(q - panda.Q_HOME).max() > 0.05


def test_commanded_torque_moves_the_arm_and_saturates(station):
    torque = np.zeros(7)
    torque[0] = 500.0  # far above tau_max: must be clipped to 87 Nm
    context = fixed_context(station, torque)
    Simulator(station, context).AdvanceTo(0.05)
    assert station.GetOutputPort("panda.velocity_estimated").Eval(context)[0] > 0.1
    assert np.all(
        np.abs(station.GetOutputPort("panda.torque_measured").Eval(context)) <= panda.TAU_MAX + 1e-9
    )


def test_hand_closes_to_the_commanded_width(station):
    context = fixed_context(station, width=0.02)
    Simulator(station, context).AdvanceTo(0.5)
    width, rate = station.GetOutputPort("hand.state_measured").Eval(context)
    assert width == pytest.approx(0.02, abs=2e-3)


def test_camera_sees_table_and_robot_with_finite_depth(station):
    context = fixed_context(station)
    rgb = station.GetOutputPort("camera0.rgb_image").Eval(context).data
    depth = station.GetOutputPort("camera0.depth_image").Eval(context).data[:, :, 0]
    label = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    assert rgb.shape == (240, 320, 4) and depth.shape == (240, 320)
    plant = station.GetSubsystemByName("plant")
    table = int(plant.GetBodyByName("table_link").index())
    robot = {int(plant.GetBodyByName(n).index()) for n in ("panda_link3", "panda_link4", "panda_hand")}
    labels = set(np.unique(label).tolist())
    assert table in labels and labels & robot
    seen = np.isin(label, [table, *robot])
    assert seen.mean() > 0.3
    assert np.all(np.isfinite(depth[seen])) and np.all(depth[seen] > 0.1)
    # Colour really differs between the table and the sky.
    assert np.abs(rgb[seen][:, :3].mean(0) - rgb[~seen][:, :3].mean(0)).max() > 30


def test_cameras_render_only_on_demand(station):
    # Nothing inside the station consumes a camera's images (no publisher, no timer): they render
    # only when someone evaluates the exported camera0.* ports.
    sensor = station.GetSubsystemByName("rgbd_sensor_camera0")
    consumers = [
        (system.get_name(), index)
        for (system, index), (source, _) in station.connection_map().items()
        if source is sensor
    ]
    assert consumers == []


NO_SOCKET_SCRIPT = """
import os, sys
import numpy as np
from pydrake.systems.analysis import Simulator
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeStation

def sockets():
    links = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            links.append(os.readlink(f"/proc/self/fd/{fd}"))
        except FileNotFoundError:  # the listing's own descriptor
            pass
    return sum(link.startswith("socket:") for link in links)

before = sockets()
station = MakeStation(load_scenario(sys.argv[1], "Smoke"))
context = station.CreateDefaultContext()
station.GetInputPort("panda.torque_commanded").FixValue(context, np.zeros(7))
station.GetInputPort("hand.position_commanded").FixValue(context, [0.08])
station.GetInputPort("hand.force_limit").FixValue(context, [20.0])
Simulator(station, context).AdvanceTo(0.05)
station.GetOutputPort("camera0.rgb_image").Eval(context)
print(sockets() - before)
"""


def test_library_opens_no_socket_without_meshcat_or_lcm():
    result = subprocess.run(
        [sys.executable, "-c", NO_SOCKET_SCRIPT, str(DEFAULT_FILE)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "0"


def test_grasp_state_reports_empty_when_closing_on_nothing(station):
    context = fixed_context(station, width=0.0)
    Simulator(station, context).AdvanceTo(0.6)
    width, _ = station.GetOutputPort("hand.state_measured").Eval(context)
    assert width < 0.002
    assert station.GetOutputPort("hand.grasp_state").Eval(context)[0] == 0.0


def test_is_holding_needs_blocked_stopped_fingers():
    from ram_drake.station.hand_sim_driver import is_holding

    assert is_holding(width=0.02, width_rate=0.0, width_commanded=0.0)  # stopped on a 2 cm object
    assert not is_holding(width=0.02, width_rate=-0.05, width_commanded=0.0)  # still closing
    assert not is_holding(width=0.0005, width_rate=0.0, width_commanded=0.0)  # closed on nothing
    assert not is_holding(width=0.08, width_rate=0.0, width_commanded=0.08)  # open, as commanded


def test_simulation_state_is_discrete_only_and_physics_poses_no_render_engine(station):
    # A continuous state (say, a controller model inside a driver) would be integrated between plant
    # steps, and a render engine in the plant's SceneGraph would be posed at every step for contact.
    assert station.CreateDefaultContext().num_continuous_states() == 0
    assert station.GetSubsystemByName("scene_graph").RendererCount() == 0


def test_camera_images_follow_the_plant_state(station):
    context = fixed_context(station)
    plant = station.GetSubsystemByName("plant")
    hand = {int(index) for index in plant.GetBodyIndices(plant.GetModelInstanceByName("hand"))}
    before = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0].copy()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    arm = plant.GetModelInstanceByName("panda")
    plant.SetPositions(plant_context, arm, panda.Q_HOME + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    after = station.GetOutputPort("camera0.label_image").Eval(context).data[:, :, 0]
    moved = np.isin(before, list(hand)) != np.isin(after, list(hand))
    assert moved.mean() > 0.002  # the hand's pixels moved with joint 1


def test_hand_driver_law_matches_is_holding_and_limits_the_reach():
    from ram_drake.station.hand_sim_driver import FINGER_KP, HandSimDriverSystem, is_holding

    driver = HandSimDriverSystem()
    context = driver.CreateDefaultContext()
    rng = np.random.default_rng(2)
    for _ in range(300):
        width_commanded, force = rng.choice([0.0, 0.08, rng.uniform(0.0, 0.08)]), rng.uniform(0.0, 80.0)
        q = rng.uniform(0.0, 0.04, 2)
        v = rng.choice([0.0, 1.0]) * rng.normal(scale=0.02, size=2)
        driver.GetInputPort("position_commanded").FixValue(context, [width_commanded])
        driver.GetInputPort("force_limit").FixValue(context, [force])
        driver.GetInputPort("state").FixValue(context, np.concatenate([q, v]))
        desired = driver.GetOutputPort("desired_state").Eval(context)
        reach = min(force, panda.GRASP_FORCE_MAX) / FINGER_KP
        np.testing.assert_allclose(desired[:2], q + np.clip(0.5 * width_commanded - q, -reach, reach))
        np.testing.assert_array_equal(desired[2:], [0.0, 0.0])
        np.testing.assert_allclose(driver.GetOutputPort("state_measured").Eval(context), [q.sum(), v.sum()])
        holding = driver.GetOutputPort("grasp_state").Eval(context)[0]
        assert holding == float(is_holding(q.sum(), v.sum(), width_commanded))
