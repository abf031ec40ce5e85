"""Where benchmark episodes run: in this process, on a pool of worker processes, or as Ray tasks.

    jobs = [EpisodeJob("open the drawer", seed, "evaluation", "ram", PerceptionSpec("MEM"))
            for seed in range(10)]
    for job, row in run_jobs(jobs, workers=2):          # rows as episodes finish, in any order
        ...

An episode is a deterministic function of its job (task, seed, split, affordance and perception
settings), so the rows are the same whatever runs them and in whatever order they finish. A
perception stack is built once per worker process from its PerceptionSpec (the memory's feature
caches are filled once by the caller, prepare_perceptions before the workers start, never by them)
and reused for every episode that worker runs; specs that differ only in retrieval or transfer
settings (the Robo-ABC-style baseline, the ablations) share one loaded backend and memory.

Executors:
- "process": `workers` processes (spawned, so the parent's rendering and torch state never leak into
  them); workers=1 runs the episodes in this process, one after the other.
- "ray": one Ray task per episode on a running cluster (ray_address, e.g. "auto" or
  "ray://head:10001") or on a local Ray instance started for the run; each Ray worker keeps its own
  perception stack across the tasks it runs.
"""

from __future__ import annotations

import copy
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

EXECUTORS = ("process", "ray")


class ExecutorError(RuntimeError):
    """The episodes cannot be run as asked (a bad worker count, Ray missing or unreachable)."""


@dataclass(frozen=True)
class PerceptionSpec:
    """How to build RAM's perception in any process: a memory directory, a feature backend and the
    RetrievalConfig / TransferConfig settings that differ from their defaults ((name, value) pairs)."""

    memory: str
    backend: str = "default"
    backend_options: tuple[tuple[str, Any], ...] = ()
    retrieval_options: tuple[tuple[str, Any], ...] = ()
    transfer_options: tuple[tuple[str, Any], ...] = ()

    @property
    def backend_key(self) -> tuple[str, tuple[tuple[str, Any], ...]]:
        return (self.backend, self.backend_options)

    def make_backend(self):
        from ram_drake.perception.features import make_backend

        return make_backend(self.backend, **dict(self.backend_options))

    def build(self, progress: Callable[[int, int], None] | None = None, backend=None):
        """A RamPerception over the memory (fills missing feature caches; progress(done, total)).
        backend: this spec's backend already loaded (default: loaded here)."""
        from ram_drake.memory.store import MemoryStore
        from ram_drake.perception.pipeline import RamPerception

        perception = RamPerception(
            MemoryStore.open(Path(self.memory)),
            backend if backend is not None else self.make_backend(),
            progress=progress,
        )
        return self.configured(perception)

    def configured(self, perception):
        """A shallow copy of a RamPerception over this spec's memory and backend, with this spec's
        retrieval and transfer settings (sharing the loaded backend and memory features)."""
        from ram_drake.perception.retrieval import RetrievalConfig
        from ram_drake.perception.transfer import TransferConfig

        configured = copy.copy(perception)
        configured.retrieval_config = RetrievalConfig(**dict(self.retrieval_options))
        configured.transfer_config = TransferConfig(**dict(self.transfer_options))
        return configured


@dataclass(frozen=True)
class EpisodeJob:
    """One benchmark episode: what run_task_episode needs, in a form any process can receive.

    affordance: the source run_task_episode gets ("oracle", "ram", "roboabc", "random"); perception:
    the spec of its RamPerception ("ram", "roboabc"); method: the name its rows are kept and
    summarised under (an ablation's "ram:cross-task"; default: the affordance).
    """

    task: str
    seed: int
    split: str
    affordance: str
    perception: PerceptionSpec | None = None
    method: str | None = None

    @property
    def method_name(self) -> str:
        return self.method or self.affordance

    @property
    def key(self) -> tuple[str, int, str, str]:
        return (self.task, self.seed, self.split, self.method_name)


@dataclass
class _WorkerState:
    """What a worker process keeps between episodes: one RamPerception per memory and backend (models
    and memory features loaded once), and each spec's configured copy of it."""

    stacks: dict[tuple, Any] = field(default_factory=dict)
    perceptions: dict[PerceptionSpec, Any] = field(default_factory=dict)

    def perception(self, spec: PerceptionSpec | None, progress: Callable[[int, int], None] | None = None):
        if spec is None:
            return None
        if spec not in self.perceptions:
            key = (spec.memory, spec.backend_key)
            if key not in self.stacks:
                self.stacks[key] = spec.build(progress)
            self.perceptions[spec] = spec.configured(self.stacks[key])
        return self.perceptions[spec]


_WORKER = _WorkerState()  # one per process: the perception stacks this process has loaded


def worker_perception(spec: PerceptionSpec | None):
    """The perception stack built from spec in this process (built on first use, then reused)."""
    return _WORKER.perception(spec)


def prepare_perceptions(
    specs: Iterable[PerceptionSpec], progress: Callable[[int, int], None] | None = None
) -> None:
    """Build each spec's perception in this process (once per run, before any worker starts): fills
    the memories' feature caches (progress(done, total) while records are encoded) and keeps the
    stacks for the episodes that run here."""
    for spec in dict.fromkeys(specs):
        _WORKER.perception(spec, progress)


def run_job(job: EpisodeJob) -> dict[str, Any]:
    """Run one episode and return its benchmark row (in whatever process calls it)."""
    from ram_drake.evaluation.baselines import RandomAffordance
    from ram_drake.evaluation.benchmark import episode_row
    from ram_drake.evaluation.episode import run_task_episode

    if job.affordance == "random":
        perception = RandomAffordance(job.seed)  # seeded by the episode
    else:
        perception = _WORKER.perception(job.perception)
    result = run_task_episode(
        job.task, seed=job.seed, split=job.split, affordance=job.affordance, perception=perception
    )
    return {"method": job.method_name, **episode_row(result)}


def available_cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_jobs(
    jobs: Iterable[EpisodeJob],
    workers: int | None = None,
    executor: str = "process",
    ray_address: str | None = None,
    run: Callable[[EpisodeJob], dict[str, Any]] = run_job,
) -> Iterator[tuple[EpisodeJob, dict[str, Any]]]:
    """(job, run(job)) for every job, as each finishes; an exception in any job is raised here.

    workers: processes for the "process" executor (default: the cores available; 1: this process,
    with the perception stacks prepare_perceptions built here).
    run: what to do with a job, a module-level function (workers receive it by reference).
    """
    jobs = list(jobs)
    if executor not in EXECUTORS:
        raise ExecutorError(f"unknown executor {executor!r}; use one of {list(EXECUTORS)}")
    if executor == "ray":
        yield from _run_on_ray(jobs, ray_address, run)
        return
    workers = available_cores() if workers is None else workers
    if workers < 1:
        raise ExecutorError(f"workers must be at least 1, got {workers}")
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            yield job, run(job)
        return
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), mp_context=context, initializer=_one_thread
    )
    with pool:
        pending: dict[Future, EpisodeJob] = {pool.submit(run, job): job for job in jobs}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield pending.pop(future), future.result()
        finally:
            for future in pending:
                future.cancel()


def _run_on_ray(
    jobs: list[EpisodeJob], address: str | None, run: Callable[[EpisodeJob], dict[str, Any]]
) -> Iterator[tuple[EpisodeJob, dict[str, Any]]]:
    try:
        import ray
    except ImportError:
        raise ExecutorError(
            "the ray executor needs Ray: pip install 'ram_drake[ray]' (or use --executor process)"
        ) from None
    started_here = not ray.is_initialized()
    if started_here:
        try:
            # Episodes import ram_drake from this checkout; a cluster's workers need it installed.
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise ExecutorError(f"cannot reach a Ray cluster at {address!r}: {error}") from None
    try:
        remote = ray.remote(num_cpus=1)(run)
        pending = {remote.remote(job): job for job in jobs}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _one_thread() -> None:
    """A worker process computes with one thread: several workers share the cores (REFERENCE section 4:
    on 2 shared cores, torch and sklearn with 2 threads each ran 20-100x slower). Set before numpy,
    torch or open3d are imported in the worker."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
