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

from tqdm import tqdm

from ram_drake.evaluation.diagnostics import summarise_rows, summary_row
from ram_drake.evaluation.episode import find_task
from ram_drake.evaluation.executors import EpisodeJob, PerceptionSpec, run_jobs
from ram_drake.tasks.registry import TASKS

EPISODES_FILE = "episodes.jsonl"


def run_benchmark(
    out_dir: str | Path,
    tasks: Iterable[str] | None = None,
    seeds: int = 3,
    affordance: str = "oracle",
    perception: PerceptionSpec | None = None,
    progress: Callable[[str], None] | None = None,
    split: str = "evaluation",
    first_seed: int = 0,
    workers: int | None = 1,
    executor: str = "process",
    ray_address: str | None = None,
    progress_bar: bool = False,
) -> dict[str, Any]:
    """Run `seeds` episodes of each task (default: all 13) and summarise them.

    A task's episodes use seeds first_seed .. first_seed + seeds - 1 on the split's objects: the
    evaluation split for reported figures; for tuning, memory-split seeds whose objects a memory
    collected from seeds 0-4 has not seen (seeds 5-9 use the memory split's instances 5-9).
    Episodes already in out_dir/episodes.jsonl (same task, seed, split and affordance) are not run
    again; each new one is appended as soon as it finishes, whichever worker ran it. perception: the
    memory and backend for affordance "ram"; its feature caches are filled here, once, before any
    worker starts. workers, executor, ray_address: see ram_drake.evaluation.executors (the rows do not
    depend on them). progress(line) is called per episode; progress_bar shows rate and ETA on stderr.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if affordance == "ram" and perception is None:
        raise ValueError("the ram affordance needs a PerceptionSpec (a memory and a feature backend)")
    names = [find_task(task).name for task in (tasks or TASKS)]
    done = {
        (row["task"], row["seed"], row.get("split", "evaluation"), row["affordance"]): row
        for row in read_episodes(out_dir)
    }
    spec = perception if affordance == "ram" else None
    seed_range = range(first_seed, first_seed + seeds)
    jobs = [EpisodeJob(name, seed, split, affordance, spec) for name in names for seed in seed_range]
    pending = [job for job in jobs if job.key not in done]
    preloaded = {}
    if spec is not None and pending:  # fill the memory's feature caches once, before any worker starts
        with tqdm(unit="record", desc="memory features", disable=not progress_bar) as features:

            def show(done: int, total: int) -> None:
                features.total = total
                features.update(done - features.n)

            preloaded[spec] = spec.build(show)
    count = len(jobs) - len(pending)
    with tqdm(total=len(jobs), initial=count, unit="episode", disable=not progress_bar) as bar:
        for job, row in run_jobs(pending, workers, executor, ray_address, preloaded):
            with open(out_dir / EPISODES_FILE, "a") as file:
                file.write(json.dumps(row) + "\n")
            done[job.key] = row
            count += 1
            bar.update()
            if progress is not None:
                verdict = "success" if row["success"] else f"failure ({row['reason'] or row['criterion']})"
                with tqdm.external_write_mode():  # above the bar
                    progress(f"[{count}/{len(jobs)}] {job.task} seed {job.seed}: {verdict}")
    rows = [done[job.key] for job in jobs]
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
        "split": result["split"],
        "affordance": result["affordance"],
        "success": result["success"],
        "dof_value": result["monitor"]["dof_value"],
        "criterion": result["monitor"]["criterion"],
        "phase": result["sequencer"]["phase"],
        "reason": result["sequencer"]["reason"],
        "sim_time_s": result["sim_time_s"],
        "wall_time_s": result["wall_time_s"],
        "diagnostics": summary_row(result["diagnostics"]),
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
    # Stage diagnostics per task (rows recorded before diagnostics existed have none).
    diagnosed = [{"task": row["task"], **row["diagnostics"]} for row in rows if row.get("diagnostics")]
    return {
        "affordance": affordance,
        "episodes_per_task": {task: len(runs) for task, runs in per_task.items()},
        "success_rate_percent": rates,
        "average_success_rate_percent": sum(rates.values()) / len(rates) if rates else 0.0,
        "diagnostics": summarise_rows(diagnosed),
        "real_time_factor": {task: _real_time_factor(runs) for task, runs in per_task.items()},
        "overall_real_time_factor": _real_time_factor(rows),
    }


def _real_time_factor(rows: list[dict[str, Any]]) -> float:
    wall = sum(row["wall_time_s"] for row in rows)
    return sum(row["sim_time_s"] for row in rows) / wall if wall > 0 else 0.0


def format_table(summary: dict[str, Any]) -> str:
    """The success table; with RAM's diagnostics, also each task's median DTM (crop px), median 3D
    direction error (deg) and the failed episodes' first wrong stages."""
    rates = summary["success_rate_percent"]
    diagnostics = summary.get("diagnostics") or {}
    perceived = any(row["median_dtm_crop_px"] is not None for row in diagnostics.values())
    speed = summary.get("real_time_factor") or {}
    width = max(len(task) for task in rates)
    header = f"{'task':<{width}}  success  episodes  x real time"
    lines = [header + ("  DTM px  dir deg  failed at" if perceived else "")]
    for task, rate in rates.items():
        episodes = summary["episodes_per_task"][task]
        line = f"{task:<{width}}  {rate:6.1f}%  {episodes:8d}  {_figure(speed.get(task), 11, 2)}"
        row = diagnostics.get(task)
        if perceived and row is not None:
            stages = ", ".join(f"{stage} {count}" for stage, count in row["failed_stages"].items())
            line += f"  {_figure(row['median_dtm_crop_px'])}  {_figure(row['median_direction_error_deg'], 7)}"
            line += f"  {stages}".rstrip()
        lines.append(line)
    overall = _figure(summary.get("overall_real_time_factor"), 11, 2)
    lines.append(f"{'average':<{width}}  {summary['average_success_rate_percent']:6.1f}%  {'':8}  {overall}")
    return "\n".join(lines)


def _figure(value: float | None, width: int = 6, decimals: int = 1) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}.{decimals}f}"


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
