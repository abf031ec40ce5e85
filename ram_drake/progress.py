"""Progress the command line shows, as counters on stderr.

Library code reports long work through a progress callback (None: silent) and never prints; the
commands pass these.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import partial


def stderr_progress(label: str, done: int, total: int) -> None:
    """`label: done/total` on one stderr line, rewritten in place; the line ends at the last one."""
    print(f"\r{label}: {done}/{total}", end="\n" if done == total else "", file=sys.stderr, flush=True)


def stderr_counter(label: str) -> Callable[[int, int], None]:
    """A progress(done, total) callback that shows `label: done/total` on stderr."""
    return partial(stderr_progress, label)
