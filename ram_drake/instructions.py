"""The one tokeniser of instructions and task texts: the task registry (which task), instruction
parsing (which task phrase and object) and records' object names all read text through it."""

from __future__ import annotations

import re

_WORD = re.compile(r"[a-z0-9][a-z0-9'-]*")
_WORD_OR_COMMA = re.compile(r"[a-z0-9][a-z0-9'-]*|,")


def instruction_words(text: str, *, commas: bool = False) -> list[str]:
    """The lower-case words of a text: letters and digits, with inner hyphens and apostrophes kept
    ("trash-can", "fridge's"); commas as words of their own when asked (they end clauses)."""
    return (_WORD_OR_COMMA if commas else _WORD).findall(text.lower())
