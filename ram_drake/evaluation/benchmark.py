"""The task-suite benchmark: success rates per task over evaluation episodes, as in the paper's table.

    ram-drake benchmark --affordance oracle --seeds 3 --out out/benchmark/oracle
    ram-drake benchmark --affordance ram --memory MEM --task "open the drawer" --seeds 20 --out ...

Each episode's result is appended to OUT/episodes.jsonl as soon as it finishes, so an interrupted run
resumes where it stopped; OUT/summary.json holds the per-task rates and OUT/success.png a bar chart.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ram_drake.evaluation.episode import find_task, run_task_episode
from ram_drake.tasks.registry import TASKS

EPISODES_FILE = "episodes.jsonl"


def run_benchmark(
    out_dir: str | Path,
    tasks: Iterable[str] | None = None,
    seeds: int = 3,
    affordance: str = "oracle",
    perception=None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run `seeds` evaluation episodes of each task (default: all 13) and summarise them.

    A task's episodes use seeds 0 .. seeds-1 on evaluation objects. Episodes already in
    out_dir/episodes.jsonl (same task, seed and affordance) are not run again.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [find_task(task).name for task in (tasks or TASKS)]
    done = {(row["task"], row["seed"], row["affordance"]): row for row in read_episodes(out_dir)}
    total = len(names) * seeds
    count = 0
    for name in names:
        for seed in range(seeds):
            count += 1
            key = (name, seed, affordance)
            if key in done:
                row = done[key]
            else:
                result = run_task_episode(name, seed=seed, affordance=affordance, perception=perception)
                row = episode_row(result)
                with open(out_dir / EPISODES_FILE, "a") as file:
                    file.write(json.dumps(row) + "\n")
                done[key] = row
            if progress is not None:
                verdict = "success" if row["success"] else f"failure ({row['reason'] or row['criterion']})"
                progress(f"[{count}/{total}] {name} seed {seed}: {verdict}")
    rows = [done[(name, seed, affordance)] for name in names for seed in range(seeds)]
    summary = summarise(rows, affordance)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_success(summary, out_dir / "success.png")
    return summary


def read_episodes(out_dir: Path) -> list[dict[str, Any]]:
    """The rows recorded so far (a torn last line from an interrupted run is ignored)."""
    path = Path(out_dir) / EPISODES_FILE
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def episode_row(result: dict[str, Any]) -> dict[str, Any]:
    """What the benchmark keeps of one episode's result."""
    return {
        "task": result["task"],
        "seed": result["seed"],
        "affordance": result["affordance"],
        "success": result["success"],
        "dof_value": result["monitor"]["dof_value"],
        "criterion": result["monitor"]["criterion"],
        "phase": result["sequencer"]["phase"],
        "reason": result["sequencer"]["reason"],
        "sim_time_s": result["sim_time_s"],
        "wall_time_s": result["wall_time_s"],
        "real_time_factor": result["real_time_factor"],
    }


def summarise(rows: list[dict[str, Any]], affordance: str) -> dict[str, Any]:
    """Success rate (%) per task and on average over tasks, as the paper reports them, and the
    real-time factor (simulated over wall-clock seconds, over all of a task's episodes, and overall)."""
    per_task: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        per_task.setdefault(row["task"], []).append(row)
    rates = {
        task: 100.0 * sum(bool(r["success"]) for r in runs) / len(runs) for task, runs in per_task.items()
    }
    return {
        "affordance": affordance,
        "episodes_per_task": {task: len(runs) for task, runs in per_task.items()},
        "success_rate_percent": rates,
        "average_success_rate_percent": sum(rates.values()) / len(rates) if rates else 0.0,
        "real_time_factor": {task: _real_time_factor(runs) for task, runs in per_task.items()},
        "overall_real_time_factor": _real_time_factor(rows),
    }


def _real_time_factor(rows: list[dict[str, Any]]) -> float:
    wall = sum(row["wall_time_s"] for row in rows)
    return sum(row["sim_time_s"] for row in rows) / wall if wall > 0 else 0.0


def format_table(summary: dict[str, Any]) -> str:
    rates = summary["success_rate_percent"]
    speed = summary["real_time_factor"]
    width = max(len(task) for task in rates)
    lines = [f"{'task':<{width}}  success  episodes  x real time"]
    for task, rate in rates.items():
        lines.append(
            f"{task:<{width}}  {rate:6.1f}%  {summary['episodes_per_task'][task]:8d}  {speed[task]:11.2f}"
        )
    lines.append(
        f"{'average':<{width}}  {summary['average_success_rate_percent']:6.1f}%  {'':8}  "
        f"{summary['overall_real_time_factor']:11.2f}"
    )
    return "\n".join(lines)


def plot_success(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = summary["success_rate_percent"]
    fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(rates) + 1.5), 3.5))
    ax.bar(range(len(rates)), list(rates.values()), color="tab:blue")
    ax.set_xticks(range(len(rates)), list(rates), rotation=45, ha="right", fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("success rate (%)")
    average = summary["average_success_rate_percent"]
    ax.axhline(average, color="k", lw=0.8, ls="--")
    ax.set_title(f"{summary['affordance']} affordance: {average:.1f}% on average")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
