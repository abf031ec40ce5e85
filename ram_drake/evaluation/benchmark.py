"""The task-suite benchmark: success rates per task and method over evaluation episodes, as the
paper's tables.

    ram-drake benchmark --affordance oracle --seeds 3 --out out/benchmark/oracle
    ram-drake benchmark --affordance ram,roboabc,random,oracle --memory MEM --seeds 10 --out DIR
    ram-drake benchmark --ablation all --memory MEM --seeds 20 --out DIR
    ram-drake benchmark --compare DIR_A DIR_B

Each episode's row is appended to OUT/episodes.jsonl as soon as it finishes, under its method's name
("ram", "roboabc", "random", "oracle", an ablation's "ram:cross-task"), so an interrupted run
resumes where it stopped and several methods share one directory. OUT/summary.json holds each
method's per-task figures, OUT/table.md the tables (evaluation.tables) and OUT/success.png the
methods side by side; an ablation run adds OUT/ablation.md and OUT/data_amount.png.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ram_drake.evaluation.baselines import (
    ABLATIONS,
    MEMORY_FRACTIONS,
    METHODS,
    PERCEIVED_METHODS,
    ROBO_ABC_RETRIEVAL,
    ROBO_ABC_TRANSFER,
)
from ram_drake.evaluation.diagnostics import summarise_rows, summary_row
from ram_drake.evaluation.episode import TaskEpisodeResult, find_task
from ram_drake.evaluation.executors import EpisodeJob, PerceptionSpec, prepare_perceptions, run_jobs
from ram_drake.tasks.registry import TASKS

EPISODES_FILE = "episodes.jsonl"
ABLATION_TASKS = ("open the drawer", "open the cabinet", "open the microwave")  # the paper's Table 3


class BenchmarkError(ValueError):
    """A benchmark was asked for something it cannot run (an unknown method or ablation, no memory)."""


@dataclass(frozen=True)
class BenchmarkMethod:
    """One column of the tables: a name, the episode's affordance source and its perception spec.
    optional: left out of a run (and named in its tables) when its backend's weights are missing."""

    name: str
    affordance: str
    perception: PerceptionSpec | None = None
    optional: bool = False

    def __post_init__(self) -> None:
        if self.affordance not in METHODS:
            raise BenchmarkError(f"unknown method {self.affordance!r}; use one of {list(METHODS)}")
        if self.affordance in PERCEIVED_METHODS and self.perception is None:
            raise BenchmarkError(f"the {self.affordance} method needs a memory (--memory DIR)")


ORACLE = BenchmarkMethod("oracle", "oracle")


def methods_from_names(names: Iterable[str], perception: PerceptionSpec | None) -> list[BenchmarkMethod]:
    """The methods for --affordance NAME[,NAME...]; perception: the memory and backend RAM uses (the
    Robo-ABC-style baseline uses them too, with its own retrieval and transfer settings)."""
    methods = []
    for name in dict.fromkeys(names):
        if name not in METHODS:
            raise BenchmarkError(f"unknown method {name!r}; use one of {list(METHODS)}")
        spec = perception if name in PERCEIVED_METHODS else None
        if name == "roboabc" and spec is not None:
            spec = replace(
                spec,
                retrieval_options=tuple(ROBO_ABC_RETRIEVAL.items()),
                transfer_options=tuple(ROBO_ABC_TRANSFER.items()),
            )
        methods.append(BenchmarkMethod(name, name, spec))
    return methods


def memory_variant(name: str, fraction: float) -> str:
    """The name of a method run on a fraction of its memory ("ram" at 1.0, "ram:memory-0.5")."""
    return name if fraction >= 1.0 else f"{name}:memory-{fraction:g}"


def with_memory_fraction(method: BenchmarkMethod, fraction: float) -> BenchmarkMethod:
    """The method with each task's records cut to `fraction` (methods without a memory: unchanged)."""
    if method.perception is None or fraction >= 1.0:
        return method
    options = dict(method.perception.retrieval_options) | {"memory_fraction": float(fraction)}
    spec = replace(method.perception, retrieval_options=tuple(options.items()))
    return BenchmarkMethod(memory_variant(method.name, fraction), method.affordance, spec)


def ablation_names(backend: str) -> list[str]:
    """Every ablation `--ablation all` runs beside full RAM: Table 3's retrieval rows, the other
    feature backends (run when their weights load) and the data-amount curve's fractions."""
    from ram_drake.perception.features import BACKEND_NAMES

    names = [name for name in ABLATIONS if name != "full"]
    names += [f"backend-{name}" for name in BACKEND_NAMES if name != backend]
    names += [f"memory-{fraction:g}" for fraction in MEMORY_FRACTIONS if fraction < 1.0]
    return names


def ablation_method(name: str, perception: PerceptionSpec) -> BenchmarkMethod:
    """RAM with one ablation: a name of ABLATIONS, "backend-NAME" or "memory-FRACTION"."""
    if name == "full":
        return BenchmarkMethod("ram", "ram", perception)
    if name in ABLATIONS:
        options = dict(perception.retrieval_options) | ABLATIONS[name]
        return BenchmarkMethod(
            f"ram:{name}", "ram", replace(perception, retrieval_options=tuple(options.items()))
        )
    if name.startswith("backend-"):
        spec = replace(perception, backend=name.removeprefix("backend-"), backend_options=())
        return BenchmarkMethod(f"ram:{name}", "ram", spec, optional=True)
    if name.startswith("memory-"):
        try:
            fraction = float(name.removeprefix("memory-"))
        except ValueError:
            fraction = -1.0
        if not 0.0 < fraction <= 1.0:
            raise BenchmarkError(f"ablation {name!r}: the memory fraction must be in (0, 1]")
        return with_memory_fraction(BenchmarkMethod("ram", "ram", perception), fraction)
    raise BenchmarkError(
        f"unknown ablation {name!r}; use all, {', '.join(ABLATIONS)}, backend-NAME or memory-FRACTION"
    )


def loadable(
    methods: Sequence[BenchmarkMethod], progress: Callable[[int, int], None] | None = None
) -> tuple[list[BenchmarkMethod], dict[str, str]]:
    """The methods whose perception can be built here (built now, in this process, filling the
    memory's feature caches once), and {name: why not} for the optional ones whose backend's weights
    are missing (a method that is not optional raises the WeightsNotFoundError)."""
    from ram_drake.perception.errors import WeightsNotFoundError

    kept, missing = [], {}
    for method in methods:
        try:
            if method.perception is not None:
                prepare_perceptions([method.perception], progress)
        except WeightsNotFoundError as error:
            if not method.optional:
                raise
            missing[method.name] = str(error)
            continue
        kept.append(method)
    return kept, missing


def run_benchmark(
    out_dir: str | Path,
    tasks: Iterable[str] | None = None,
    seeds: int = 3,
    methods: Sequence[BenchmarkMethod] = (ORACLE,),
    progress: Callable[[str], None] | None = None,
    split: str = "evaluation",
    first_seed: int = 0,
    workers: int | None = 1,
    executor: str = "process",
    ray_address: str | None = None,
    progress_bar: bool = False,
    ablation: bool = False,
) -> dict[str, Any]:
    """Run `seeds` episodes of each task (default: all 13) for each method, and summarise them.

    A task's episodes use seeds first_seed .. first_seed + seeds - 1 on the split's objects: the
    evaluation split for reported figures; for tuning, memory-split seeds whose objects a memory
    collected from seeds 0-4 has not seen (seeds 5-9 use the memory split's instances 5-9). Every
    method runs the same episodes. Episodes already in out_dir/episodes.jsonl (same task, seed, split
    and method) are not run again; each new one is appended as soon as it finishes, whichever worker
    ran it. The methods' perception is built here first, once (filling the memory's feature caches
    before any worker starts); an ablation whose backend's weights are missing is left out and named
    in ablation.md. workers, executor, ray_address: see ram_drake.evaluation.executors (the rows do
    not depend on them). progress(line) is called per episode; progress_bar shows rate and ETA on
    stderr. ablation: also write ablation.md and data_amount.png.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [find_task(task).name for task in (tasks or TASKS)]
    done = {_row_key(row): row for row in read_episodes(out_dir)}
    memories = {m.name: memory_fingerprint(m.perception.memory) for m in methods if m.perception is not None}
    _check_same_memory(out_dir, done.values(), memories)
    seed_range = range(first_seed, first_seed + seeds)

    def jobs_of(method: BenchmarkMethod) -> list[EpisodeJob]:
        return [
            EpisodeJob(name, seed, split, method.affordance, method.perception, method.name)
            for name in names
            for seed in seed_range
        ]

    pending_methods = [m for m in methods if any(job.key not in done for job in jobs_of(m))]
    with tqdm(unit="record", desc="memory features", disable=not progress_bar) as features:

        def show(count: int, total: int) -> None:
            features.total = total
            features.update(count - features.n)

        ready, missing = loadable(pending_methods, show)
    methods = [m for m in methods if m not in pending_methods or m in ready]
    # Interleaved by episode, so each method's figures grow together and the workers stay busy.
    jobs = [job for group in zip(*(jobs_of(m) for m in methods), strict=True) for job in group]
    pending = [job for job in jobs if job.key not in done]
    count = len(jobs) - len(pending)
    with tqdm(total=len(jobs), initial=count, unit="episode", disable=not progress_bar) as bar:
        for job, row in run_jobs(pending, workers, executor, ray_address):
            if job.method_name in memories:
                row = {**row, "memory": memories[job.method_name]}
            with open(out_dir / EPISODES_FILE, "a") as file:
                file.write(json.dumps(row) + "\n")
            done[job.key] = row
            count += 1
            bar.update()
            if progress is not None:
                verdict = "success" if row["success"] else f"failure ({row['reason'] or row['criterion']})"
                with tqdm.external_write_mode():  # above the bar
                    progress(
                        f"[{count}/{len(jobs)}] {job.method_name}: {job.task} seed {job.seed}: {verdict}"
                    )
    rows = [done[job.key] for job in jobs]
    summary = summarise_methods(rows, [m.name for m in methods])
    summary.update({"tasks": names, "seeds": list(seed_range), "split": split, "unavailable": missing})
    write_outputs(out_dir, summary, ablation)
    return summary


def memory_fingerprint(memory: str | Path) -> str:
    """A short hash of a memory's record table: a row carries the one its episode retrieved from."""
    from ram_drake.memory.store import TABLE_FILE

    path = Path(memory) / TABLE_FILE
    return hashlib.sha256(path.read_bytes() if path.exists() else b"").hexdigest()[:12]


def _check_same_memory(out_dir: Path, rows: Iterable[dict[str, Any]], memories: dict[str, str]) -> None:
    """A resumed run must not mix episodes over different memories under one method's name (rows
    from before fingerprints were kept carry none and are taken as they are)."""
    for row in rows:
        expected, found = memories.get(method_of(row)), row.get("memory")
        if expected is not None and found is not None and found != expected:
            raise BenchmarkError(
                f"{out_dir / EPISODES_FILE} holds {method_of(row)} episodes run on another memory "
                f"(records fingerprint {found}, this memory's is {expected}): give a new --out, or "
                "remove that file to run them again"
            )


def write_outputs(out_dir: Path, summary: dict[str, Any], ablation: bool = False) -> None:
    """summary.json, table.md and success.png (and with ablation, ablation.md and data_amount.png)."""
    from ram_drake.evaluation import tables

    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "table.md").write_text(tables.results_markdown(summary))
    tables.plot_success(summary, out_dir / "success.png")
    if ablation:
        (out_dir / "ablation.md").write_text(tables.ablation_markdown(summary))
        tables.plot_data_amount(summary, out_dir / "data_amount.png")


def _row_key(row: dict[str, Any]) -> tuple[str, int, str, str]:
    """A row's (task, seed, split, method); rows written before methods had names carry the affordance."""
    return (row["task"], row["seed"], row.get("split", "evaluation"), method_of(row))


def method_of(row: dict[str, Any]) -> str:
    return row.get("method") or row["affordance"]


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


def episode_row(result: TaskEpisodeResult) -> dict[str, Any]:
    """What the benchmark keeps of one episode's result."""
    return {
        "task": result.task,
        "seed": result.seed,
        "split": result.split,
        "affordance": result.affordance,
        "success": result.success,
        "dof_value": result.monitor.dof_value,
        "criterion": result.monitor.criterion,
        "phase": result.simulation.phase,
        "reason": result.simulation.reason,
        "sim_time_s": result.simulation.sim_time,
        "wall_time_s": result.simulation.wall_time,
        "diagnostics": summary_row(result.diagnostics),
        "real_time_factor": result.real_time_factor,
    }


def summarise_methods(rows: list[dict[str, Any]], methods: Sequence[str] | None = None) -> dict[str, Any]:
    """{"methods": {name: summarise(its rows)}} for each method (default: in the rows' order)."""
    by_method: dict[str, list[dict[str, Any]]] = {name: [] for name in methods or ()}
    for row in rows:
        by_method.setdefault(method_of(row), []).append(row)
    return {"methods": {name: summarise(runs, name) for name, runs in by_method.items() if runs}}


def summarise(rows: list[dict[str, Any]], method: str) -> dict[str, Any]:
    """One method's success rate (%) per task and on average over tasks, as the paper reports them,
    its stage diagnostics per task (medians, first failing stages: diagnostics.summarise_rows), and
    the real-time factor (simulated over wall-clock seconds, per task and overall)."""
    per_task: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        per_task.setdefault(row["task"], []).append(row)
    rates = {
        task: 100.0 * sum(bool(r["success"]) for r in runs) / len(runs) for task, runs in per_task.items()
    }
    # Stage diagnostics per task (rows recorded before diagnostics existed have none).
    diagnosed = [{"task": row["task"], **row["diagnostics"]} for row in rows if row.get("diagnostics")]
    return {
        "method": method,
        "affordance": rows[0].get("affordance", method) if rows else method,
        "episodes_per_task": {task: len(runs) for task, runs in per_task.items()},
        "successes_per_task": {
            task: sum(bool(r["success"]) for r in runs) for task, runs in per_task.items()
        },
        "success_rate_percent": rates,
        "average_success_rate_percent": sum(rates.values()) / len(rates) if rates else 0.0,
        "diagnostics": summarise_rows(diagnosed),
        "overall_diagnostics": summarise_rows([{**row, "task": "all"} for row in diagnosed]).get("all"),
        "real_time_factor": {task: _real_time_factor(runs) for task, runs in per_task.items()},
        "overall_real_time_factor": _real_time_factor(rows),
    }


def _real_time_factor(rows: list[dict[str, Any]]) -> float:
    wall = sum(row["wall_time_s"] for row in rows)
    return sum(row["sim_time_s"] for row in rows) / wall if wall > 0 else 0.0


def combine_results(dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """The rows of several result directories, one per (task, seed, split, method): a method's rows
    from two directories are merged; the same episode in both counts once (the first directory's)."""
    rows: dict[tuple, dict[str, Any]] = {}
    for directory in dirs:
        found = read_episodes(Path(directory))
        if not found:
            raise BenchmarkError(f"{directory} holds no benchmark episodes ({EPISODES_FILE})")
        for row in found:
            rows.setdefault(_row_key(row), row)
    return list(rows.values())


def compare_results(dir_a: Path, dir_b: Path) -> list[dict[str, Any]]:
    """Per method and task, B's success against A's: episodes and successes of each, the difference
    in percentage points, and on the episodes both ran (same task, seed, split), how many B won
    (A failed) and lost. Methods are paired by name; two directories of one method each are paired
    whatever their names."""
    rows_a, rows_b = combine_results([dir_a]), combine_results([dir_b])
    names_a = list(dict.fromkeys(method_of(row) for row in rows_a))
    names_b = list(dict.fromkeys(method_of(row) for row in rows_b))
    pairs = [(name, name) for name in names_a if name in names_b]
    if not pairs and len(names_a) == 1 and len(names_b) == 1:
        pairs = [(names_a[0], names_b[0])]
    if not pairs:
        raise BenchmarkError(f"no method in common: {dir_a} has {names_a}, {dir_b} has {names_b}")
    table = []
    for name_a, name_b in pairs:
        a = {
            (r["task"], r["seed"], r.get("split", "evaluation")): r for r in rows_a if method_of(r) == name_a
        }
        b = {
            (r["task"], r["seed"], r.get("split", "evaluation")): r for r in rows_b if method_of(r) == name_b
        }
        for task in dict.fromkeys(key[0] for key in [*a, *b]):
            task_a = [r for key, r in a.items() if key[0] == task]
            task_b = [r for key, r in b.items() if key[0] == task]
            both = [key for key in a if key[0] == task and key in b]
            table.append(
                {
                    "method": name_a if name_a == name_b else f"{name_a} -> {name_b}",
                    "task": task,
                    "episodes_a": len(task_a),
                    "successes_a": sum(bool(r["success"]) for r in task_a),
                    "episodes_b": len(task_b),
                    "successes_b": sum(bool(r["success"]) for r in task_b),
                    "paired": len(both),
                    "won": sum(bool(b[key]["success"]) and not a[key]["success"] for key in both),
                    "lost": sum(bool(a[key]["success"]) and not b[key]["success"] for key in both),
                }
            )
    return table
