"""The benchmark command: per-task success of several methods on the same episodes, resumable, the
paper's tables (Table 1, Table 3, Fig. 6), comparisons of result directories."""

import json

import pytest

from ram_drake.cli import main
from ram_drake.evaluation import episode as episodes
from ram_drake.evaluation.benchmark import (
    BenchmarkError,
    BenchmarkMethod,
    compare_results,
    loadable,
    memory_fingerprint,
    methods_from_names,
    read_episodes,
    run_benchmark,
    summarise,
    summarise_methods,
)
from ram_drake.evaluation.executors import PerceptionSpec
from ram_drake.evaluation.tables import results_markdown
from tests.doubles.results import fake_result


@pytest.mark.slow
def test_benchmark_runs_resumes_and_summarises(tmp_path, capsys):
    out = tmp_path / "bench"
    assert (
        main(["benchmark", "--task", "pickup the bottle", "--seeds", "1", "--out", str(out), "--json"]) == 0
    )
    summary = json.loads(capsys.readouterr().out)["methods"]["oracle"]
    rows = read_episodes(out)
    assert [(row["task"], row["seed"], row["method"]) for row in rows] == [("pickup the bottle", 0, "oracle")]
    assert summary["success_rate_percent"]["pickup the bottle"] == 100.0 * rows[0]["success"]
    assert rows[0]["real_time_factor"] == pytest.approx(rows[0]["sim_time_s"] / rows[0]["wall_time_s"])
    assert summary["overall_real_time_factor"] == pytest.approx(rows[0]["real_time_factor"])
    assert (out / "success.png").stat().st_size > 1000 and "oracle" in (out / "table.md").read_text()
    # A second run finds the episode already recorded and runs nothing new.
    assert main(["benchmark", "--task", "pickup the bottle", "--seeds", "1", "--out", str(out)]) == 0
    assert len(read_episodes(out)) == 1
    assert "average" in capsys.readouterr().out


def test_summary_averages_over_tasks():
    rows = [
        {"task": "a", "success": True, "sim_time_s": 8.0, "wall_time_s": 2.0},
        {"task": "a", "success": False, "sim_time_s": 4.0, "wall_time_s": 2.0},
        {"task": "b", "success": True, "sim_time_s": 6.0, "wall_time_s": 4.0},
    ]
    summary = summarise(rows, "oracle")
    assert summary["success_rate_percent"] == {"a": 50.0, "b": 100.0}
    assert summary["successes_per_task"] == {"a": 1, "b": 1}
    assert summary["average_success_rate_percent"] == 75.0
    # Real-time factors are simulated over wall-clock seconds summed over the episodes.
    assert summary["real_time_factor"] == {"a": 3.0, "b": 1.5}
    assert summary["overall_real_time_factor"] == 18.0 / 8.0
    table = results_markdown({"methods": {"oracle": summary}})
    assert "| oracle (ground truth) | 50 | 100 | 75.0 |" in table and "2.25" in table


def test_torn_last_line_is_ignored(tmp_path):
    (tmp_path / "episodes.jsonl").write_text(
        '{"task": "a", "seed": 0, "affordance": "oracle", "success": true}\n{"ta'
    )
    assert len(read_episodes(tmp_path)) == 1


def test_a_validation_run_uses_the_memory_split_from_the_first_seed(tmp_path, capsys, monkeypatch):
    calls = []

    def episode(task, seed, split, affordance, perception):
        calls.append((task, seed, split))
        return fake_result(task, seed, split, affordance, seed == 6)

    monkeypatch.setattr(episodes, "run_task_episode", episode)
    argv = ["benchmark", "--task", "pickup the mug", "--split", "memory", "--first-seed", "5", "--seeds", "2"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path)]) == 0
    assert calls == [("pickup the mug", 5, "memory"), ("pickup the mug", 6, "memory")]
    assert [(row["seed"], row["split"]) for row in read_episodes(tmp_path)] == [(5, "memory"), (6, "memory")]
    assert "50.0%" in capsys.readouterr().out
    assert main([*argv, "--workers", "1", "--out", str(tmp_path)]) == 0 and len(calls) == 2  # resumed
    assert main(["benchmark", "--seeds", "0", "--out", str(tmp_path)]) == 2


def test_an_interrupted_run_resumes_without_rerunning_finished_episodes(tmp_path, monkeypatch):
    calls = []

    def episode(task, seed, split, affordance, perception):
        if len(calls) == 3:
            raise KeyboardInterrupt  # the user stops the run during the fourth episode
        calls.append((affordance, seed))
        return fake_result(task, seed, split, affordance, True)

    monkeypatch.setattr(episodes, "run_task_episode", episode)
    methods = methods_from_names(["random", "oracle"], None)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(tmp_path, ["pickup the mug"], seeds=3, methods=methods, workers=1)
    finished = [(row["method"], row["seed"]) for row in read_episodes(tmp_path)]
    assert finished == [("random", 0), ("oracle", 0), ("random", 1)]  # each kept as it finished
    calls.clear()
    summary = run_benchmark(tmp_path, ["pickup the mug"], seeds=3, methods=methods, workers=1)
    assert calls == [("oracle", 1), ("random", 2), ("oracle", 2)]  # only the episodes not yet run
    assert len(read_episodes(tmp_path)) == 6
    assert {name: m["episodes_per_task"] for name, m in summary["methods"].items()} == {
        "random": {"pickup the mug": 3},
        "oracle": {"pickup the mug": 3},
    }


def test_summary_and_table_carry_the_stage_diagnostics_and_failure_taxonomy():
    def row(success, dtm, direction, stage, approach_torque=0.5):
        diagnostics = {
            "dtm_crop_px": dtm,
            "direction_error_deg": direction,
            "failed_stage": stage,
            "approach_torque_nm": approach_torque,
        }
        return {
            "task": "open the drawer",
            "affordance": "ram",
            "success": success,
            "sim_time_s": 1.0,
            "wall_time_s": 2.0,
            "diagnostics": diagnostics,
        }

    rows = [
        row(True, 0.0, 5.0, None, 40.0),
        row(False, 30.0, 80.0, "transfer"),
        row(False, 2.0, 60.0, "lifting"),
    ]
    summary = summarise(rows, "ram")
    figures = summary["diagnostics"]["open the drawer"]
    assert figures["median_dtm_crop_px"] == 2.0 and figures["median_direction_error_deg"] == 60.0
    assert figures["failed_stages"] == {"transfer": 1, "lifting": 1}
    assert summary["overall_diagnostics"]["failed_stages"] == {"transfer": 1, "lifting": 1}
    assert figures["approach_collisions"] == 1  # the success hit something on its way (40 Nm)
    table = results_markdown({"methods": {"ram": summary}, "tasks": ["open the drawer"]})
    # success, episodes, DTM, direction, real time, hit on the way, failures by stage (perception ...).
    assert "| open the drawer | 33% (1/3) | 3 | 2.0 | 60.0 | 0.50 | 1 | 0 | 0 | 1 | 1 | 0 | 0 |" in table
    # Rows recorded before diagnostics existed still summarise.
    bare = {"task": "a", "success": True, "sim_time_s": 1.0, "wall_time_s": 2.0}
    assert "| a | 100% (1/1) | 1 | - | - |" in results_markdown(
        {"methods": {"oracle": summarise([bare], "oracle")}}
    )


@pytest.fixture(scope="module")
def memory_dir(tmp_path_factory):
    """A small synthetic memory (drawers, cabinets, microwaves) for the perceived methods' specs."""
    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.synthetic import build_synthetic_memory

    root = tmp_path_factory.mktemp("memory") / "store"
    build_synthetic_memory(MemoryStore.open(root, create=True), 6, 160, 120, seed=2)
    return root


@pytest.fixture
def patch_backend(monkeypatch):
    """Perception specs build the fast PatchBackend whatever backend they name (the episodes are fakes)."""
    from tests.doubles.perception import PatchBackend

    monkeypatch.setattr(PerceptionSpec, "make_backend", lambda spec: PatchBackend())


def perceiving_episode(calls):
    """A fake run_task_episode that notes which perception settings each method's episode got."""

    def episode(task, seed, split, affordance, perception):
        settings = None
        if affordance in ("ram", "roboabc"):
            settings = (perception.retrieval_config, perception.transfer_config)
        calls.append((affordance, settings))
        success = {"ram": seed < 2, "roboabc": seed < 1, "random": False, "oracle": True}[affordance]
        return fake_result(
            task, seed, split, affordance, success, dtm=None if affordance == "oracle" else 4.0
        )

    return episode


def test_one_command_writes_table_1_for_ram_the_baselines_and_the_oracle(
    tmp_path, memory_dir, patch_backend, monkeypatch, capsys
):
    calls = []
    monkeypatch.setattr(episodes, "run_task_episode", perceiving_episode(calls))
    out = tmp_path / "table1"
    argv = ["benchmark", "--affordance", "ram,roboabc,random,oracle", "--memory", str(memory_dir)]
    argv += ["--task", "open the drawer", "--task", "pickup the mug", "--seeds", "3", "--workers", "1"]
    assert main([*argv, "--out", str(out)]) == 0
    assert len(calls) == 2 * 3 * 4
    ram = next(settings for affordance, settings in calls if affordance == "ram")
    roboabc = next(settings for affordance, settings in calls if affordance == "roboabc")
    assert ram[0].use_task_retrieval and not roboabc[0].use_task_retrieval
    assert not roboabc[0].semantic_text_score and roboabc[1].candidate_records == 1
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["methods"]) == ["ram", "roboabc", "random", "oracle"]
    assert summary["methods"]["ram"]["success_rate_percent"]["open the drawer"] == pytest.approx(200 / 3)
    table = (out / "table.md").read_text()
    assert "| method | O drawer | P mug | average |" in table
    assert "| RAM | 67 | 67 | 66.7 |" in table and "| Robo-ABC-style | 33 | 33 | 33.3 |" in table
    assert (
        "| random contact | 0 | 0 | 0.0 |" in table
        and "| oracle (ground truth) | 100 | 100 | 100.0 |" in table
    )
    assert "Where2Act and VRB are left out" in table and "| VRB* (paper) | 8 | 28 | 30.77 |" in table
    assert (out / "success.png").stat().st_size > 5000
    assert "| RAM | 67 | 67 | 66.7 |" in capsys.readouterr().out


def test_a_run_resumes_only_over_the_memory_its_rows_came_from(
    tmp_path, memory_dir, patch_backend, monkeypatch, capsys
):
    calls = []
    monkeypatch.setattr(episodes, "run_task_episode", perceiving_episode(calls))
    argv = ["benchmark", "--affordance", "ram,oracle", "--task", "open the drawer", "--seeds", "2"]
    argv += ["--workers", "1", "--out", str(tmp_path / "out")]
    assert main([*argv, "--memory", str(memory_dir)]) == 0
    rows = read_episodes(tmp_path / "out")
    fingerprint = memory_fingerprint(memory_dir)
    assert {row["method"]: row.get("memory") for row in rows} == {"ram": fingerprint, "oracle": None}
    assert main([*argv, "--memory", str(memory_dir)]) == 0 and len(calls) == 4  # resumed: nothing to run
    from ram_drake.memory.store import MemoryStore
    from ram_drake.perception.synthetic import build_synthetic_memory

    other = tmp_path / "other"
    build_synthetic_memory(MemoryStore.open(other, create=True), 3, 160, 120, seed=5)
    with pytest.raises(BenchmarkError, match="ram episodes run on another memory"):
        run_benchmark(
            tmp_path / "out",
            ["open the drawer"],
            seeds=2,
            methods=methods_from_names(["ram"], PerceptionSpec(str(other))),
            workers=1,
        )
    capsys.readouterr()
    assert main([*argv, "--memory", str(other)]) == 2
    error = capsys.readouterr().err
    assert "another memory" in error and "give a new --out" in error and "Traceback" not in error
    assert len(calls) == 4 and len(read_episodes(tmp_path / "out")) == 4


def test_ablations_write_table_3_and_the_data_amount_curve(tmp_path, memory_dir, patch_backend, monkeypatch):
    calls = []
    monkeypatch.setattr(episodes, "run_task_episode", perceiving_episode(calls))
    out = tmp_path / "ablation"
    argv = [
        "benchmark",
        "--ablation",
        "no-geometric-retrieval,cross-task,memory-0.5",
        "--memory",
        str(memory_dir),
    ]
    assert main([*argv, "--seeds", "2", "--workers", "1", "--out", str(out)]) == 0
    assert len(calls) == 3 * 2 * 4  # the paper's three open tasks, 2 seeds, full RAM and 3 ablations
    configs = {(s[0].use_geometric_retrieval, s[0].cross_task, s[0].memory_fraction) for _, s in calls}
    assert configs == {(True, False, 1.0), (False, False, 1.0), (True, True, 1.0), (True, False, 0.5)}
    ablation = (out / "ablation.md").read_text()
    assert "| w/o geometric retrieval | 100.0 | 4.00 | 100 | 100 | 100 | 26.7 | 9.36 |" in ablation
    assert "| full pipeline | 100.0 | 4.00 | 100 | 100 | 100 | 38.3 | 3.39 |" in ablation
    assert "| 0.5 | 100.0 | 4.00 |" in ablation and "| 1 | 100.0 | 4.00 |" in ablation
    assert (out / "data_amount.png").stat().st_size > 5000
    assert (
        main(["benchmark", "--ablation", "no-lifting", "--memory", str(memory_dir), "--out", str(out)]) == 2
    )
    assert main(["benchmark", "--ablation", "all", "--affordance", "oracle", "--out", str(out)]) == 2
    assert main([*argv, "--memory-fraction", "0.5", "--out", str(out)]) == 2
    assert main(["benchmark", "--memory-fraction", "0", "--out", str(out)]) == 2


def test_an_ablation_whose_backend_cannot_load_is_left_out_and_named(monkeypatch):
    from ram_drake.evaluation import benchmark
    from ram_drake.perception.errors import WeightsNotFoundError

    def prepare(specs, progress=None):
        if any(spec.backend == "clip" for spec in specs):
            raise WeightsNotFoundError("no CLIP weights here")

    monkeypatch.setattr(benchmark, "prepare_perceptions", prepare)
    spec = PerceptionSpec("/memory")
    clip = BenchmarkMethod("ram:backend-clip", "ram", PerceptionSpec("/memory", "clip"), optional=True)
    kept, missing = loadable([BenchmarkMethod("ram", "ram", spec), clip])
    assert [m.name for m in kept] == ["ram"] and missing == {"ram:backend-clip": "no CLIP weights here"}
    with pytest.raises(WeightsNotFoundError):  # a method asked for by name is never dropped silently
        loadable([BenchmarkMethod("ram", "ram", PerceptionSpec("/memory", "clip"))])


def write_rows(directory, method, outcomes, task="open the drawer"):
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "episodes.jsonl", "a") as file:
        for seed, success in enumerate(outcomes):
            row = {"method": method, "task": task, "seed": seed, "split": "evaluation", "affordance": "ram"}
            row.update({"success": success, "sim_time_s": 1.0, "wall_time_s": 1.0})
            file.write(json.dumps(row) + "\n")


def test_compare_prints_per_task_differences_with_episode_counts(tmp_path, capsys):
    write_rows(tmp_path / "a", "ram", [True, False, False, True])
    write_rows(tmp_path / "b", "ram", [True, True, False, False, True])
    write_rows(tmp_path / "b", "ram", [True], task="pickup the mug")
    rows = compare_results(tmp_path / "a", tmp_path / "b")
    drawer = next(row for row in rows if row["task"] == "open the drawer")
    assert (drawer["episodes_a"], drawer["successes_a"], drawer["episodes_b"], drawer["successes_b"]) == (
        4,
        2,
        5,
        3,
    )
    assert (drawer["paired"], drawer["won"], drawer["lost"]) == (4, 1, 1)
    assert main(["benchmark", "--compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    printed = capsys.readouterr().out
    assert "open the drawer     50.0% (2/4)     60.0% (3/5)   +10.0       4    1     1" in printed
    assert "all                 50.0% (2/4)     66.7% (4/6)   +16.7       4    1     1" in printed
    assert "pickup the mug" in printed and "100.0% (1/1)" in printed
    # Two directories of one method each are compared whatever the methods' names.
    write_rows(tmp_path / "c", "ram:cross-task", [False, False, False, False])
    assert compare_results(tmp_path / "a", tmp_path / "c")[0]["method"] == "ram -> ram:cross-task"
    assert main(["benchmark", "--compare", str(tmp_path / "a"), str(tmp_path / "nothing")]) == 2


def test_table_rebuilds_the_tables_of_several_result_directories(tmp_path):
    write_rows(tmp_path / "ram", "ram", [True, False])
    write_rows(tmp_path / "oracle", "oracle", [True, True])
    assert (
        main(
            [
                "benchmark",
                "--table",
                str(tmp_path / "ram"),
                str(tmp_path / "oracle"),
                "--out",
                str(tmp_path / "t"),
            ]
        )
        == 0
    )
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert {name: m["average_success_rate_percent"] for name, m in summary["methods"].items()} == {
        "ram": 50.0,
        "oracle": 100.0,
    }
    assert (tmp_path / "t" / "success.png").exists() and "| RAM | 50 | 50.0 |" in (
        tmp_path / "t" / "table.md"
    ).read_text()
    assert summarise_methods([], ["ram"]) == {"methods": {}}
