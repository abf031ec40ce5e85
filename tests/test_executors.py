"""Benchmark episodes on worker processes and Ray: the same rows whatever runs them, errors surfaced."""

import os

import pytest

from ram_drake.evaluation.benchmark import methods_from_names, read_episodes, run_benchmark
from ram_drake.evaluation.executors import EpisodeJob, ExecutorError, available_cores, run_jobs
from tests.doubles.episode_jobs import fail_on_seed_two, square_seed

JOBS = [EpisodeJob("pickup the mug", seed, "evaluation", "oracle") for seed in range(4)]


def test_worker_processes_return_every_row_once_whatever_their_number():
    serial = {job.key: row["value"] for job, row in run_jobs(JOBS, workers=1, run=square_seed)}
    pool = list(run_jobs(JOBS, workers=2, run=square_seed))
    assert {job.key: row["value"] for job, row in pool} == serial
    assert sorted(job.seed for job, _ in pool) == [0, 1, 2, 3]
    assert os.getpid() not in {row["pid"] for _, row in pool}  # ran in the workers, not here
    assert available_cores() >= 1


def test_an_episode_that_raises_stops_the_run_with_its_error():
    with pytest.raises(ValueError, match="episode 2 broke"):
        list(run_jobs(JOBS, workers=2, run=fail_on_seed_two))
    with pytest.raises(ExecutorError, match="workers must be at least 1"):
        list(run_jobs(JOBS, workers=0, run=square_seed))
    with pytest.raises(ExecutorError, match="unknown executor 'slurm'"):
        list(run_jobs(JOBS, executor="slurm", run=square_seed))


def test_ray_runs_the_jobs_as_tasks_on_a_local_instance():
    pytest.importorskip("ray")
    jobs = [*JOBS[:2], EpisodeJob("pickup the mug", 0, "evaluation", "random", method="random")]
    rows = {
        job.key: (row["value"], row["pid"]) for job, row in run_jobs(jobs, executor="ray", run=square_seed)
    }
    assert {key: value for key, (value, _) in rows.items()} == {
        JOBS[0].key: 0,
        JOBS[1].key: 1,
        ("pickup the mug", 0, "evaluation", "random"): 0,  # jobs of several methods are told apart
    }
    assert os.getpid() not in {pid for _, pid in rows.values()}  # Ray's workers ran them


def test_jobs_are_keyed_by_their_method():
    ram = EpisodeJob("open the drawer", 0, "evaluation", "ram")
    ablated = EpisodeJob("open the drawer", 0, "evaluation", "ram", method="ram:cross-task")
    assert ram.key != ablated.key and ablated.method_name == "ram:cross-task" and ram.method_name == "ram"


@pytest.mark.slow
def test_real_episodes_give_the_same_rows_on_one_or_two_workers(tmp_path):
    # The oracle and the random baseline (seeded by the episode, drawn in whichever worker runs it).
    methods = methods_from_names(["oracle", "random"], None)

    def run(workers):
        out = tmp_path / f"workers{workers}"
        run_benchmark(out, ["pickup the bottle"], seeds=1, methods=methods, workers=workers)
        drop = ("wall_time_s", "real_time_factor")
        return [{k: v for k, v in row.items() if k not in drop} for row in read_episodes(out)]

    one, two = run(1), run(2)
    assert sorted(one, key=lambda row: row["method"]) == sorted(two, key=lambda row: row["method"])
    assert {row["method"] for row in one} == {"oracle", "random"}
    oracle = next(row for row in one if row["method"] == "oracle")
    assert oracle["success"]
    assert next(row for row in one if row["method"] == "random")["diagnostics"]["dtm_crop_px"] is not None
