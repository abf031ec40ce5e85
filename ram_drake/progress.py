"""Progress the command line shows, as counters on stderr.

Library code reports long work through a progress callback (None: silent) and never prints; the
commands pass these.
"""

from __future__ import annotations

import sys
from functools import partial


def stderr_progress(label: str, done: int, total: int) -> None:
    """`label: done/total` on one stderr line, rewritten in place; the line ends at the last one."""
    print(f"\r{label}: {done}/{total}", end="\n" if done == total else "", file=sys.stderr, flush=True)


# A progress(done, total) for ensure_memory_features, as every command that builds a perception shows it.
feature_caching = partial(stderr_progress, "caching memory features")
