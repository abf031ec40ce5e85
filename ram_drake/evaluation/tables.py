"""The benchmark's tables and plots, from its summary (evaluation.benchmark.summarise_methods).

- results_markdown: Table 1 (success per task, methods side by side) with the paper's figures from
  its own harness below it, then each method's per-task figures: success, median DTM, median 3D
  direction error and the failure taxonomy (the first failing stage, counted per task);
- ablation_markdown: Table 3 (SR and DTM of each ablation on the ablation tasks, the paper's beside)
  and the data-amount figures of Fig. 6;
- plot_success, plot_data_amount: the same as PNG bar chart and curve;
- comparison_text: `ram-drake benchmark --compare`'s per-task differences.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ram_drake.evaluation.diagnostics import FAILURE_STAGES

METHOD_TITLES = {
    "ram": "RAM",
    "roboabc": "Robo-ABC-style",
    "random": "random contact",
    "oracle": "oracle (ground truth)",
}
# The paper's Table 1 (IsaacGym, a flying Franka gripper, 50 trials per task), in TASKS order; None
# where a method does not apply (Where2Act: articulated objects only).
PAPER_TABLE1: dict[str, list[float | None]] = {
    "Where2Act": [2, 34, 2, 54, 2, 68, 2, 0, None, None, None, None, None],
    "VRB*": [8, 62, 6, 56, 16, 66, 4, 12, 10, 18, 28, 44, 60],
    "Robo-ABC*": [20, 58, 22, 60, 30, 46, 30, 28, 26, 40, 54, 66, 60],
    "RAM": [38, 68, 32, 76, 32, 50, 66, 54, 38, 46, 56, 72, 64],
}
PAPER_TABLE1_AVERAGE = {"Where2Act": 20.50, "VRB*": 30.77, "Robo-ABC*": 41.54, "RAM": 52.62}
# The paper's Table 3 (Open drawer, cabinet, microwave; 20 episodes each): (SR %, DTM px) by our names.
PAPER_TABLE3: dict[str, tuple[float, float]] = {
    "ram:no-task-retrieval": (31.7, 4.99),
    "ram:no-semantic-filter": (33.3, 6.69),
    "ram:no-geometric-retrieval": (26.7, 9.36),
    "ram:cross-task": (25.0, 9.33),
    "ram:backend-clip": (15.0, 57.4),
    "ram:backend-dinov2": (23.3, 5.09),
    "ram:backend-sd_dinov2": (36.7, 3.04),
    "ram": (38.3, 3.39),
}
ABLATION_TITLES = {
    "ram:no-task-retrieval": "w/o task retrieval",
    "ram:no-semantic-filter": "w/o semantic filtering",
    "ram:no-geometric-retrieval": "w/o geometric retrieval",
    "ram:cross-task": "cross-task (own task withheld)",
    "ram": "full pipeline",
}


def method_title(name: str) -> str:
    """A method's name in a table ("ram:cross-task" -> "RAM cross-task")."""
    base, _, variant = name.partition(":")
    title = METHOD_TITLES.get(base, base)
    return f"{title} {variant}" if variant else title


def task_header(task: str) -> str:
    """A short column title: "open the drawer" -> "O drawer" (as the paper's O, C, P)."""
    words = task.split()
    verb, rest = words[0], [word for word in words[1:] if word not in ("the", "a", "an")]
    return f"{verb[:1].upper()} {' '.join(rest)}"


def _cell(value: float | None, decimals: int = 1) -> str:
    return "-" if value is None else f"{value:.{decimals}f}"


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def results_markdown(summary: dict[str, Any]) -> str:
    """Table 1 and every method's per-task figures as Markdown."""
    from ram_drake.tasks.registry import TASKS

    methods = summary["methods"]
    tasks = list(
        summary.get("tasks") or dict.fromkeys(t for m in methods.values() for t in m["success_rate_percent"])
    )
    seeds = summary.get("seeds") or []
    lines = [
        "# Benchmark",
        "",
        f"{len(tasks)} task(s), {len(seeds) or '?'} episode(s) per task and method "
        f"({summary.get('split', 'evaluation')} split"
        + (f", seeds {seeds[0]}-{seeds[-1]}" if seeds else "")
        + "), every method on the same episodes.",
        "",
        "## Table 1: success rate (%) per task",
        "",
    ]
    header = ["method", *(task_header(task) for task in tasks), "average"]
    rows = []
    for name, method in methods.items():
        rates = method["success_rate_percent"]
        rows.append(
            [
                method_title(name),
                *(_cell(rates.get(task), 0) for task in tasks),
                _cell(method["average_success_rate_percent"]),
            ]
        )
    lines += _markdown(header, rows)
    lines += [
        "",
        "Success rates in this project's harness: Drake, a Panda arm under impedance control grasping "
        "(or pushing) at the affordance's contact and moving along its direction; the task's success "
        "predicate on the DoF of interest. Where2Act and VRB are left out: they need their trained "
        "networks, which are not available here. The paper's figures for every method come from its "
        "own harness (IsaacGym, a flying gripper, 50 trials per task) and are not comparable cell by "
        "cell; they are shown apart below.",
        "",
    ]
    paper_tasks = [task for task in tasks if task in TASKS]
    if paper_tasks:
        lines += ["Paper, Table 1 (another harness):", ""]
        index = {task: i for i, task in enumerate(TASKS)}
        paper_rows = [
            [
                f"{name} (paper)",
                *(_cell(values[index[task]], 0) for task in paper_tasks),
                _cell(PAPER_TABLE1_AVERAGE[name], 2),
            ]
            for name, values in PAPER_TABLE1.items()
        ]
        lines += _markdown(
            ["method", *(task_header(task) for task in paper_tasks), "average (13 tasks)"], paper_rows
        )
        lines.append("")
    unavailable = summary.get("unavailable") or {}
    for name, method in methods.items():
        lines += [f"## {method_title(name)} (`{name}`): per task", ""]
        lines += _markdown(*_method_rows(method, tasks))
        lines.append("")
    if unavailable:
        lines += ["Left out (their backend's weights are missing here):", ""]
        lines += [f"- `{name}`: {why}" for name, why in unavailable.items()]
        lines.append("")
    lines += [
        "DTM: the transferred contact's distance to the target part's mask, in pixels of the 384 px "
        "object-centric crop (0 on the part). Direction error: the angle between the lifted direction "
        "and the part's true motion at the contact. Failures count each failed episode's first wrong "
        "stage (perception raised; retrieval: wrong task or object; transfer: contact off the part or "
        "2D direction > 30 deg off; lifting: c3D > 2 cm off or direction > 30 deg off; grasp; motion). "
        "Hit on the way: episodes whose arm felt 12 Nm or more of external joint torque on its way to the "
        "grasp (where a real Panda's collision reflex would stop it), successful or not.",
        "",
    ]
    return "\n".join(lines)


def _method_rows(method: dict[str, Any], tasks: Sequence[str]) -> tuple[list[str], list[list[str]]]:
    header = ["task", "success", "episodes", "median DTM px", "median dir. error deg", "x real time"]
    header += ["hit on the way"]
    header += [f"failed: {stage}" for stage in FAILURE_STAGES]
    diagnostics = method.get("diagnostics") or {}
    rows = []
    for task in tasks:
        if task not in method["success_rate_percent"]:
            continue
        figures = diagnostics.get(task) or {}
        stages = figures.get("failed_stages") or {}
        successes = method.get("successes_per_task", {}).get(task)
        episodes = method["episodes_per_task"][task]
        rows.append(
            [
                task,
                f"{method['success_rate_percent'][task]:.0f}%"
                + ("" if successes is None else f" ({successes}/{episodes})"),
                str(episodes),
                _cell(figures.get("median_dtm_crop_px")),
                _cell(figures.get("median_direction_error_deg")),
                _cell((method.get("real_time_factor") or {}).get(task), 2),
                _cell(figures.get("approach_collisions"), 0),
                *(str(stages.get(stage, 0)) for stage in FAILURE_STAGES),
            ]
        )
    overall = method.get("overall_diagnostics") or {}
    stages = overall.get("failed_stages") or {}
    rows.append(
        [
            "all",
            f"{method['average_success_rate_percent']:.1f}% (task average)",
            str(sum(method["episodes_per_task"].values())),
            _cell(overall.get("median_dtm_crop_px")),
            _cell(overall.get("median_direction_error_deg")),
            _cell(method.get("overall_real_time_factor"), 2),
            _cell(overall.get("approach_collisions"), 0),
            *(str(stages.get(stage, 0)) for stage in FAILURE_STAGES),
        ]
    )
    return header, rows


def ablation_tasks(summary: dict[str, Any]) -> list[str]:
    """The tasks every RAM variant ran (RAM itself may have run more, for Table 1), in task order."""
    methods = summary["methods"]
    variants = [m for name, m in methods.items() if name == "ram" or name.startswith("ram:")]
    tasks = list(
        summary.get("tasks") or dict.fromkeys(t for m in variants for t in m["success_rate_percent"])
    )
    return [task for task in tasks if all(task in m["success_rate_percent"] for m in variants)]


def _variant_figures(method: dict[str, Any], tasks: Sequence[str]) -> tuple[float | None, float | None]:
    """(SR %, DTM px) over `tasks`: the per-task success rates and median DTMs averaged over the tasks
    (every task weighs the same, as in the paper's averages)."""
    rates = [method["success_rate_percent"][task] for task in tasks if task in method["success_rate_percent"]]
    diagnostics = method.get("diagnostics") or {}
    dtms = [diagnostics.get(task, {}).get("median_dtm_crop_px") for task in tasks]
    dtms = [value for value in dtms if value is not None]
    return (sum(rates) / len(rates) if rates else None, sum(dtms) / len(dtms) if dtms else None)


def ablation_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Table 3's rows from a summary: each RAM variant's SR and DTM on the ablation tasks, with the
    paper's where it has the row; the full pipeline last, as the paper prints it."""
    methods = summary["methods"]
    tasks = ablation_tasks(summary)
    names = [name for name in methods if name.startswith("ram:") and not name.startswith("ram:memory-")]
    names += ["ram"] if "ram" in methods else []
    rows = []
    for name in names:
        method = methods[name]
        success, dtm = _variant_figures(method, tasks)
        variant = name.partition(":")[2]
        rows.append(
            {
                "method": name,
                "title": ABLATION_TITLES.get(name, f"backend {variant.removeprefix('backend-')}"),
                "success_rate_percent": success,
                "dtm_crop_px": dtm,
                "per_task": {task: method["success_rate_percent"].get(task) for task in tasks},
                "paper": PAPER_TABLE3.get(name),
            }
        )
    return rows


def data_amount_rows(summary: dict[str, Any]) -> list[tuple[float, float | None, float | None]]:
    """(memory fraction, SR %, DTM px) of RAM on each memory fraction run, on the ablation tasks."""
    tasks = ablation_tasks(summary)
    points = []
    for name, method in summary["methods"].items():
        if name == "ram" or name.startswith("ram:memory-"):
            fraction = 1.0 if name == "ram" else float(name.removeprefix("ram:memory-"))
            points.append((fraction, *_variant_figures(method, tasks)))
    return sorted(points)


def ablation_markdown(summary: dict[str, Any]) -> str:
    """Table 3 and the data-amount figures as Markdown."""
    rows = ablation_rows(summary)
    tasks = ablation_tasks(summary)
    seeds = summary.get("seeds") or []
    lines = [
        "# Ablations (the paper's Table 3 and Fig. 6)",
        "",
        f"RAM on {', '.join(tasks)}, {len(seeds)} episodes each "
        f"({summary.get('split', 'evaluation')} split), the same episodes for every row. SR: success "
        "rate, DTM: median distance of the transferred contact to the part's mask (384 px "
        "object-centric crop), each averaged over the tasks. The paper's figures come from its "
        "harness (IsaacGym, DIFT features, 20 episodes per task; its DTM in its own image pixels).",
        "",
    ]
    header = ["ablation", "SR %", "DTM px", *(task_header(task) for task in tasks), "paper SR %", "paper DTM"]
    table = [
        [
            row["title"],
            _cell(row["success_rate_percent"]),
            _cell(row["dtm_crop_px"], 2),
            *(_cell(row["per_task"].get(task), 0) for task in tasks),
            _cell(row["paper"][0] if row["paper"] else None),
            _cell(row["paper"][1] if row["paper"] else None, 2),
        ]
        for row in rows
    ]
    lines += _markdown(header, table)
    unavailable = summary.get("unavailable") or {}
    if unavailable:
        lines += ["", "Not run (their backend's weights are missing here):", ""]
        lines += [f"- `{name}`: {why}" for name, why in unavailable.items()]
    points = data_amount_rows(summary)
    if points:
        lines += ["", "## Data amount (Fig. 6): each task's records cut to a fraction", ""]
        lines += _markdown(
            ["memory fraction", "SR %", "DTM px"],
            [[f"{fraction:g}", _cell(rate), _cell(dtm, 2)] for fraction, rate, dtm in points],
        )
        lines += ["", "Plot: data_amount.png. Each task keeps ceil(fraction x its records), at least one."]
    return "\n".join(lines) + "\n"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_success(summary: dict[str, Any], path: Path) -> None:
    """Success per task, the methods' bars side by side, each method's average in its legend."""
    plt = _pyplot()
    methods = summary["methods"]
    tasks = list(
        summary.get("tasks") or dict.fromkeys(t for m in methods.values() for t in m["success_rate_percent"])
    )
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(min(16.0, max(6.0, 0.25 * len(methods) * len(tasks) + 4.0)), 4.0))
    for index, (name, method) in enumerate(methods.items()):
        rates = [method["success_rate_percent"].get(task, 0.0) for task in tasks]
        offsets = [t + (index - (len(methods) - 1) / 2) * width for t in range(len(tasks))]
        label = f"{method_title(name)}: {method['average_success_rate_percent']:.1f}%"
        ax.bar(offsets, rates, width, label=label)
    ax.set_xticks(
        range(len(tasks)), [task_header(task) for task in tasks], rotation=45, ha="right", fontsize=8
    )
    ax.set_ylim(0, 100)
    ax.set_ylabel("success rate (%)")
    ax.legend(
        fontsize=7, title="average over tasks", title_fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0)
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_data_amount(summary: dict[str, Any], path: Path) -> None:
    """RAM's success (and DTM) against the memory fraction (the paper's Fig. 6)."""
    plt = _pyplot()
    points = data_amount_rows(summary)
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    rates = [(p[0], p[1]) for p in points if p[1] is not None]
    ax.plot([r[0] for r in rates], [r[1] for r in rates], "o-", color="tab:blue")
    ax.set_xlabel("fraction of each task's memory records")
    ax.set_ylabel("success rate (%)", color="tab:blue")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, 1.05)
    dtm = [(p[0], p[2]) for p in points if p[2] is not None]
    if dtm:
        twin = ax.twinx()
        twin.plot([d[0] for d in dtm], [d[1] for d in dtm], "s--", color="tab:red")
        twin.set_ylabel("median DTM (px)", color="tab:red")
        twin.set_ylim(bottom=0)
    ax.set_title("RAM with less memory", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def comparison_text(rows: Sequence[dict[str, Any]], label_a: str, label_b: str) -> str:
    """benchmark.compare_results as a text table: B's success minus A's, per method and task, and over
    all of a method's episodes."""

    def rate(successes: int, episodes: int) -> str:
        return f"{100.0 * successes / episodes:.1f}% ({successes}/{episodes})" if episodes else "-"

    def line(task: str, row: dict[str, Any]) -> str:
        delta = "-"
        if row["episodes_a"] and row["episodes_b"]:
            a = 100.0 * row["successes_a"] / row["episodes_a"]
            delta = f"{100.0 * row['successes_b'] / row['episodes_b'] - a:+.1f}"
        return (
            f"{task:<{width}}  {rate(row['successes_a'], row['episodes_a']):>14}  "
            f"{rate(row['successes_b'], row['episodes_b']):>14}  {delta:>6}  {row['paired']:6d}  "
            f"{row['won']:3d}  {row['lost']:4d}"
        )

    width = max(len(row["task"]) for row in rows)
    lines = [f"A: {label_a}", f"B: {label_b}"]
    for method in dict.fromkeys(row["method"] for row in rows):
        header = f"{'task':<{width}}  {'A':>14}  {'B':>14}  {'B - A':>6}  paired  won  lost"
        lines += ["", f"{method}:", header]
        own = [row for row in rows if row["method"] == method]
        lines += [line(row["task"], row) for row in own]
        keys = ("successes_a", "episodes_a", "successes_b", "episodes_b", "paired", "won", "lost")
        lines.append(line("all", {key: sum(row[key] for row in own) for key in keys}))
    lines += [
        "",
        "B - A: percentage points; paired: episodes both ran (same task, seed, split); won / lost: of "
        "those, B succeeded where A failed / the reverse.",
    ]
    return "\n".join(lines)
