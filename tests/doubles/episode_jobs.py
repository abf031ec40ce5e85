"""Stand-in episode functions for the executor tests: importable by worker processes and Ray workers."""

import os


def square_seed(job):
    """A deterministic row, and which process computed it."""
    return {"seed": job.seed, "value": job.seed**2, "pid": os.getpid()}


def fail_on_seed_two(job):
    if job.seed == 2:
        raise ValueError("episode 2 broke")
    return {"seed": job.seed}
