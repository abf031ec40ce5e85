"""The benchmark command: per-task success rates from real episodes, resumable, with a plot."""

import json

import pytest

from ram_drake.cli import main
from ram_drake.evaluation.benchmark import format_table, read_episodes, summarise

pytestmark = pytest.mark.slow


def test_benchmark_runs_resumes_and_summarises(tmp_path, capsys):
    out = tmp_path / "bench"
    assert (
        main(["benchmark", "--task", "pickup the bottle", "--seeds", "1", "--out", str(out), "--json"]) == 0
    )
    summary = json.loads(capsys.readouterr().out)
    rows = read_episodes(out)
    assert [(row["task"], row["seed"], row["affordance"]) for row in rows] == [
        ("pickup the bottle", 0, "oracle")
    ]
    assert summary["success_rate_percent"]["pickup the bottle"] == 100.0 * rows[0]["success"]
    assert rows[0]["real_time_factor"] == pytest.approx(rows[0]["sim_time_s"] / rows[0]["wall_time_s"])
    assert summary["overall_real_time_factor"] == pytest.approx(rows[0]["real_time_factor"])
    assert (out / "success.png").stat().st_size > 1000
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
    assert summary["average_success_rate_percent"] == 75.0
    # Real-time factors are simulated over wall-clock seconds summed over the episodes.
    assert summary["real_time_factor"] == {"a": 3.0, "b": 1.5}
    assert summary["overall_real_time_factor"] == 18.0 / 8.0
    table = format_table(summary)
    assert "75.0%" in table and "2.25" in table


def test_torn_last_line_is_ignored(tmp_path):
    (tmp_path / "episodes.jsonl").write_text(
        '{"task": "a", "seed": 0, "affordance": "oracle", "success": true}\n{"ta'
    )
    assert len(read_episodes(tmp_path)) == 1


def test_a_validation_run_uses_the_memory_split_from_the_first_seed(tmp_path, capsys, monkeypatch):
    from ram_drake.evaluation import episode as episodes

    calls = []

    def episode(task, seed, split, affordance, perception):
        calls.append((task, seed, split))
        monitor = {"dof_value": 0.0, "criterion": ">= 0.1 m"}
        return {
            "task": task,
            "seed": seed,
            "split": split,
            "affordance": affordance,
            "success": seed == 6,
            "monitor": monitor,
            "sequencer": {"phase": "done", "reason": ""},
            "sim_time_s": 1.0,
            "wall_time_s": 1.0,
            "real_time_factor": 1.0,
            "diagnostics": {},
        }

    monkeypatch.setattr(episodes, "run_task_episode", episode)
    argv = ["benchmark", "--task", "pickup the mug", "--split", "memory", "--first-seed", "5", "--seeds", "2"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path)]) == 0
    assert calls == [("pickup the mug", 5, "memory"), ("pickup the mug", 6, "memory")]
    assert [(row["seed"], row["split"]) for row in read_episodes(tmp_path)] == [(5, "memory"), (6, "memory")]
    assert "50.0%" in capsys.readouterr().out
    assert main([*argv, "--workers", "1", "--out", str(tmp_path)]) == 0 and len(calls) == 2  # resumed
    assert main(["benchmark", "--seeds", "0", "--out", str(tmp_path)]) == 2


def test_summary_and_table_carry_rams_stage_diagnostics():
    def row(success, dtm, direction, stage):
        diagnostics = {"dtm_crop_px": dtm, "direction_error_deg": direction, "failed_stage": stage}
        return {
            "task": "a",
            "success": success,
            "sim_time_s": 1.0,
            "wall_time_s": 2.0,
            "diagnostics": diagnostics,
        }

    rows = [row(True, 0.0, 5.0, None), row(False, 30.0, 80.0, "transfer"), row(False, 2.0, 60.0, "lifting")]
    summary = summarise(rows, "ram")
    figures = summary["diagnostics"]["a"]
    assert figures["median_dtm_crop_px"] == 2.0 and figures["median_direction_error_deg"] == 60.0
    assert figures["failed_stages"] == {"transfer": 1, "lifting": 1}
    table = format_table(summary)
    assert "DTM px" in table and "transfer 1, lifting 1" in table
    # Rows recorded before diagnostics existed still summarise, without the columns.
    bare = {"task": "a", "success": True, "sim_time_s": 1.0, "wall_time_s": 2.0}
    assert "DTM px" not in format_table(summarise([bare], "oracle"))
