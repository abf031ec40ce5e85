"""The impedance controller LeafSystem on the simulated Panda: step responses and torque limits."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from ram_drake import panda
from ram_drake.control.ik import tcp_pose
from ram_drake.control.impedance import CartesianImpedanceGains, inertia_shaped_damping
from ram_drake.control.impedance_config import ImpedanceControllerConfig
from ram_drake.messages import ImpedanceSetpoint
from ram_drake.station.scenario import load_scenario
from ram_drake.station.station import MakeArmControllerPlant
from ram_drake.systems.step_response import Response, simulate_response

SCENARIO = load_scenario(
    Path(__file__).resolve().parents[1] / "diagrams" / "default.yaml", "Default", "{cameras: {}}"
)
PERIOD = ImpedanceControllerConfig().control_period


@pytest.fixture(scope="module")
def controller_plant():
    return MakeArmControllerPlant(SCENARIO)


def assert_within_torque_limits(response: Response) -> None:
    assert np.all(np.abs(response.torque) <= panda.TAU_MAX[:, None] + 1e-9)
    assert response.max_torque_rate() <= panda.DTAU_MAX * (1 + 1e-9)


def test_joint_step_settles_without_overshoot(controller_plant):
    step = np.array([0.2, 0.15, -0.1, 0.15, 0.2, -0.15, 0.3])
    q_goal = panda.Q_HOME + step
    response = simulate_response(
        SCENARIO, ImpedanceSetpoint("joint", q_goal), 2.5, controller_plant=controller_plant
    )
    progress = (response.q - panda.Q_HOME[:, None]) / step[:, None]
    assert progress.max() <= 1.05
    assert np.abs(response.q[:, -1] - q_goal).max() < 0.01
    assert_within_torque_limits(response)


@pytest.mark.parametrize("axis", [0, 2])
def test_cartesian_step_settles_without_overshoot(controller_plant, axis):
    X_start = tcp_pose(controller_plant, panda.Q_HOME)
    X_goal = X_start.copy()
    X_goal[axis, 3] += 0.05
    setpoint = ImpedanceSetpoint("cartesian", panda.Q_HOME, X_WG_desired=X_goal)
    response = simulate_response(SCENARIO, setpoint, 2.5, controller_plant=controller_plant)
    assert response.overshoot(X_start[:3, 3], X_goal[:3, 3]) <= 0.05
    assert response.settling_time(X_start[:3, 3], X_goal[:3, 3]) < 1.5
    assert np.linalg.norm(response.p_WG[-1] - X_goal[:3, 3]) < 0.005
    assert_within_torque_limits(response)


def test_far_setpoint_saturates_at_tau_max_and_the_rate_limit(controller_plant):
    q_goal = panda.Q_HOME.copy()
    q_goal[0] += 1.5  # 600 Nm/rad x 1.5 rad: far beyond joint 1's 87 Nm
    response = simulate_response(
        SCENARIO, ImpedanceSetpoint("joint", q_goal), 0.3, controller_plant=controller_plant
    )
    assert response.torque[0].max() == pytest.approx(panda.TAU_MAX[0])
    assert_within_torque_limits(response)
    # Reaching 87 Nm from 0 at 1000 Nm/s takes at least 87 ms.
    first = response.times[np.argmax(response.torque[0] >= panda.TAU_MAX[0] - 1e-9)]
    assert first >= 0.087 - 1e-9


def test_disturbance_is_rejected_back_to_the_setpoint(controller_plant):
    X_home = tcp_pose(controller_plant, panda.Q_HOME)
    kick = np.array([0.5, -0.4, 0.3, 0.5, 0.0, 0.0, 0.0])  # rad/s
    setpoint = ImpedanceSetpoint("cartesian", panda.Q_HOME, X_WG_desired=X_home)
    response = simulate_response(
        SCENARIO, setpoint, 2.0, initial_velocity=kick, controller_plant=controller_plant
    )
    excursion = np.linalg.norm(response.p_WG - X_home[:3, 3], axis=1)
    assert excursion.max() > 0.01  # the kick really moved the hand
    assert excursion[-1] < 0.003
    assert_within_torque_limits(response)


def test_without_a_setpoint_it_only_damps(controller_plant):
    # An unconnected setpoint means "stay where you are": no pull anywhere, damping only.
    response = simulate_response(SCENARIO, None, 1.0, controller_plant=controller_plant)
    assert np.abs(response.torque).max() < 0.5
    assert np.abs(response.q[:, -1] - panda.Q_HOME).max() < 1e-3
    # Kicked, the arm is braked to a stop where the kick took it. Measured: at rest within 1e-8 rad/s
    # after 1 s, 0.023 rad from home; a controller that commands nothing lets it swing on at 0.39 rad/s,
    # and one with stiffness would pull it back to Q_HOME.
    kick = np.array([0.5, -0.4, 0.3, 0.5, 0.0, 0.0, 0.0])  # rad/s
    kicked = simulate_response(SCENARIO, None, 1.0, initial_velocity=kick, controller_plant=controller_plant)
    assert np.abs(kicked.dq[:, -1]).max() < 1e-3
    assert np.abs(kicked.torque).max() > 5.0  # it really acted
    assert np.sum(kicked.torque * kicked.dq, axis=0).max() < 1e-6  # only ever taking energy out
    assert np.abs(kicked.q[:, -1] - panda.Q_HOME).max() > 0.01


@pytest.mark.parametrize(
    "hardware_file, name", [("hardware.yaml", "Hardware"), ("hardware_libfranka.yaml", "Hardware")]
)
def test_hardware_controller_model_lacks_the_simulation_rotor_inertia(hardware_file, name):
    hardware = load_scenario(Path(__file__).resolve().parents[1] / "diagrams" / hardware_file, name)
    models = {
        name: MakeArmControllerPlant(scenario) for name, scenario in (("sim", SCENARIO), ("hw", hardware))
    }
    mass, damping = {}, {}
    gains = CartesianImpedanceGains.isotropic()
    for name, plant in models.items():
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, panda.Q_HOME)
        mass[name] = plant.CalcMassMatrix(context)
        J = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kV,
            plant.GetFrameByName("panda_tcp"),
            np.zeros(3),
            plant.world_frame(),
            plant.world_frame(),
        )
        damping[name] = inertia_shaped_damping(gains, J, mass[name], 1.0).damping
    np.testing.assert_allclose(mass["sim"] - mass["hw"], 0.1 * np.eye(7), atol=1e-12)
    # Lighter apparent inertia, less damping for the same stiffness, in every direction.
    assert np.linalg.eigvalsh(damping["sim"] - damping["hw"]).min() > -1e-9
    assert np.trace(damping["hw"]) < 0.95 * np.trace(damping["sim"])
