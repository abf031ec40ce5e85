"""The one check of a parsed mapping's fields (memory rows, task and object specs, stage options):
a mapping, nothing required missing, nothing unknown. The checks of each field's value stay with
the type that owns it."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def check_fields(
    data: Any,
    required: Iterable[str],
    known: Iterable[str],
    where: str,
    error: type[Exception] = ValueError,
) -> None:
    """Raises `error`, naming `where`, what is missing or unknown and the fields there are, unless
    data is a mapping with every `required` field and no field outside `known` (which includes the
    required ones)."""
    required, known = list(required), sorted(set(known) | set(required))
    if not isinstance(data, dict):
        raise error(f"{where}: expected a mapping of the fields {known}, got {type(data).__name__}")
    missing = [name for name in required if name not in data]
    unknown = sorted(set(data) - set(known))
    problems = []
    if missing:
        problems.append(f"missing field(s) {missing}")
    if unknown:
        problems.append(f"unknown field(s) {unknown}")
    if problems:
        raise error(f"{where}: {', '.join(problems)}; the fields are {known} (required: {required})")
