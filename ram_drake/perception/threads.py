"""numpy's BLAS held to one thread while perception's small numpy work runs.

OpenBLAS keeps its worker threads spinning for a while after each call. On a machine with few cores
those threads take the cores from torch's next pass: measured on 2 cores, the encoder ran twice as
slow right after a numpy matrix product. The matrices perception hands numpy hold a few thousand
rows, so one thread costs them nothing.
threadpoolctl's threadpool_limits inspects every loaded library on each call (3 ms); the controller
here does that once.
"""

from __future__ import annotations

from functools import lru_cache

from threadpoolctl import ThreadpoolController


@lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


def single_threaded_blas():
    """A context in which numpy's BLAS runs on one thread (restored after)."""
    return _controller().limit(limits=1, user_api="blas")
