"""The control stack end to end with the oracle affordance (issue: the control stack's acceptance).

Each episode is 5-10 s of simulated time; they are marked slow but run in CI.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ram_drake import panda
from ram_drake.evaluation.episode import run_task_episode

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]


def assert_torques_within_limits(result) -> None:
    assert np.all(np.array(result.simulation.max_abs_torque) <= panda.TAU_MAX + 1e-9)
    assert max(result.simulation.max_torque_rate) <= panda.DTAU_MAX * (1 + 1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_oracle_opens_the_drawer(seed):
    result = run_task_episode("open the drawer", seed=seed)
    assert result.success, result.simulation
    assert result.monitor.dof_value >= 0.15
    assert result.simulation.phase == "done"
    assert [phase for _, phase in result.simulation.phases][:7] == [
        "plan",
        "perceive",
        "pregrasp",
        "approach",
        "close",
        "post_contact",
        "release",
    ]
    assert_torques_within_limits(result)


@pytest.mark.parametrize("seed", [0, 1])
def test_oracle_picks_up_the_mug(seed):
    result = run_task_episode("pickup the mug", seed=seed)
    assert result.success, result.simulation
    assert result.monitor.best_dof_value >= 0.10
    assert not result.monitor.failed
    assert_torques_within_limits(result)


def test_simulate_command_prints_one_json_object_with_the_predicate(tmp_path):
    command = [
        sys.executable,
        "-m",
        "ram_drake.cli",
        "simulate",
        "--affordance",
        "oracle",
        "--task",
        "open the drawer",
        "--seed",
        "0",
        "--json",
        "--no-meshcat",
        "--out",
        str(tmp_path),
    ]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert completed.returncode == 0, completed.stderr
    result = json.loads(completed.stdout)
    assert result["success"] is True
    assert result["success"] == (result["monitor"]["dof_value"] >= 0.15)
    assert result["task"] == "open the drawer" and result["affordance"] == "oracle"
    assert json.loads((tmp_path / "result.json").read_text())["success"] is True


def test_planning_failure_ends_the_episode_with_its_reason(monkeypatch):
    from ram_drake.control import grasp_planner

    def no_grasps(*args, **kwargs):
        raise grasp_planner.GraspError("no candidate (forced by the test)")

    monkeypatch.setattr(grasp_planner, "sample_grasp_cloud", no_grasps)
    # It plans once the arm is in its perception posture (2.3 s in), so 3 s are enough to fail.
    result = run_task_episode("open the drawer", seed=0, time_limit=3.0)
    assert not result.success
    assert result.simulation.phase == "failed"
    assert "forced by the test" in result.simulation.reason


def test_the_episode_is_sampled_on_its_grid_and_stops_where_the_sampler_says():
    from ram_drake.evaluation.episode import prepare_task_episode
    from ram_drake.systems.episode import run_episode

    run = prepare_task_episode("open the drawer", seed=0)
    samples = []  # (sample time, the context's time)

    def on_sample(t: float) -> bool:
        samples.append((t, run.context.get_time()))
        return t >= 0.2 - 1e-9

    result = run_episode(run.simulator, time_limit=1.0, done=on_sample, period=0.05)
    times = np.array(samples)
    assert np.allclose(times[:, 0], [0.05, 0.1, 0.15, 0.2], atol=1e-12)  # on the grid, not drifting
    assert np.array_equal(times[:, 0], times[:, 1])  # sampled where the simulation stands
    assert result.sim_time == pytest.approx(0.2, abs=1e-12) and not result.finished
