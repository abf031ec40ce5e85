"""The object named in a task text ("open the drawer" -> "drawer"), for records' object names."""

from __future__ import annotations

from ram_drake.instructions import instruction_words
from ram_drake.memory.record import RecordError

# Verbs and particles that open manipulation instructions; articles and quantifiers before the noun.
_LEADING_WORDS = frozenset(
    "open close shut pick pickup lift grab grasp take pull push turn rotate slide press move put place "
    "raise lower flip up down out off on please the a an this that these those some my your".split()
)
# A preposition ends the object's noun phrase: "open the drawer of the desk" -> "drawer".
_PREPOSITIONS = frozenset(
    "of from on in into onto to with at by for under over near and then using inside off".split()
)


def object_name_from_task(task: str) -> str:
    """The object's noun phrase in a manipulation task: "Pick up the mug from the table." -> "mug".

    Drops leading verbs, particles and articles, and stops at the first preposition. Raises
    RecordError when no object is left ("open up").
    """
    words = instruction_words(task)
    start = 0
    while start < len(words) and words[start] in _LEADING_WORDS:
        start += 1
    phrase = []
    for word in words[start:]:
        if word in _PREPOSITIONS:
            break
        phrase.append(word)
    if not phrase:
        raise RecordError(f"no object name found in task {task!r}; give the object name explicitly")
    return " ".join(phrase)
