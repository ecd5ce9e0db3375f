"""What looks like a child's personal data in text an experimenter types: an id, a marker.

``looks_like_name``: an id holding a pronounceable word of three letters or more (``Aiko``,
``tanaka3``) may be a name; codes such as ``P03`` or ``P-7KQ3`` hold none. ``personal_data_hints``:
what an operator's marker is checked for (a name, an age, a date, a contact, a school), to warn the
operator, not to refuse: the marker is kept as it was typed. Heuristics, both: they catch the usual
slips, not every way of naming someone.
"""

from __future__ import annotations

import re

_WORD = re.compile(r"[A-Za-z]{3,}")
_VOWELS = set("aeiouyAEIOUY")


def looks_like_name(participant: str) -> str | None:
    """The word in ``participant`` that could be a name (three letters or more with a vowel), else None."""
    for match in _WORD.finditer(participant):
        if _VOWELS & set(match.group()):
            return match.group()
    return None


_HINTS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("a name", re.compile(r"\b(name|named|called|surname)\b", re.I)),
    ("a name", re.compile(r"\b[A-Z][a-z]+ [A-Z]\.")),  # "Aiko T."
    ("an age", re.compile(r"\b(age|aged)\s*:?\s*\d|\b\d{1,2}\s*(years?|yrs?|y/?o)\b", re.I)),
    ("a date", re.compile(r"\b\d{1,4}[./-]\d{1,2}[./-]\d{1,4}\b|\b(born|birthday|date of birth|dob)\b", re.I)),
    # a phone: an international number, or three groups of 3-4 digits (not a date's 4-2-2)
    ("a contact", re.compile(r"\S+@\S+\.\w+|\+\d[\d ()-]{7,}\d|\b\d{3,4}[ -]\d{3,4}[ -]\d{3,4}\b", re.I)),
    ("a contact", re.compile(r"\b(address|street|phone|email)\b", re.I)),
    ("a school", re.compile(r"\b(school|kindergarten|nursery|daycare)\b", re.I)),
)


def personal_data_hints(note: str) -> list[str]:
    """What in an operator's note looks like personal data (``["a name", "an age"]``), each once."""
    found: list[str] = []
    for what, pattern in _HINTS:
        if what not in found and pattern.search(note):
            found.append(what)
    return found


def marker_warning(note: str) -> str | None:
    """The warning an operator gets for a marker that looks like personal data, else None."""
    hints = personal_data_hints(note)
    if not hints:
        return None
    return (
        f"marker {note!r} looks like it holds personal data ({', '.join(hints)}); it is kept in the step "
        "log as typed: note what happened, not who the child is"
    )
