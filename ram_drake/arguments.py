"""argparse types for numeric command-line values: a bad value is refused while the arguments are
parsed (exit status 2, the flag named by argparse), before any model, store or simulator is loaded.

Only the standard library here: the commands modules import this at `ram-drake --help` time.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

SEED_MAX = 2**32 - 1  # numpy's and Drake's generators take 32-bit seeds


def finite_float(minimum: float = -math.inf, strictly_above: bool = False) -> Callable[[str], float]:
    """A float type that refuses NaN, infinities and values below `minimum` (or not above it)."""
    bound = f"> {minimum:g}" if strictly_above else f">= {minimum:g}"
    expected = "a finite number" + ("" if minimum == -math.inf else f" {bound}")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        too_low = value <= minimum if strictly_above else value < minimum
        if not math.isfinite(value) or too_low:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "finite_float"  # argparse names the type in its messages
    return parse


non_negative_float = finite_float(0.0)
positive_float = finite_float(0.0, strictly_above=True)


def bounded_int(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An int type that refuses values outside [minimum, maximum]."""
    expected = f"an integer in [{minimum}, {maximum}]" if maximum is not None else f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "bounded_int"
    return parse


seed = bounded_int(0, SEED_MAX)


def output_directory(text: str) -> Path:
    """A directory to write into (created later if absent); an existing file of that name, or of
    a directory above it, is refused."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text} is an existing file, not a directory: name a directory (created if absent)"
        )
    _check_parents(path, text)
    return path


def output_file(text: str) -> Path:
    """A file to write (its directory created later if absent); an existing directory of that name,
    or a file where a directory above it would be, is refused."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory: name the file to write")
    _check_parents(path, text)
    return path


def _check_parents(path: Path, text: str) -> None:
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            raise argparse.ArgumentTypeError(
                f"{text}: {parent} is an existing file, so nothing can be written under it"
            )
