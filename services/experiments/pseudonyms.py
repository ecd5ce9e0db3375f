"""Participant ids that say nothing about the child: random pseudonyms, and the check of an id.

A pseudonym is ``P-`` and four random characters ending in a digit, e.g. ``P-7KQ3``. The characters
hold no vowel, nor Y (no word, no name can be spelled), and none of 0, 1, I, L, O, U (nothing to misread
when it is written on a form). Its last character is the participant number of the study's
counterbalancing rule (``study.order_for``: odd meets A first, even B first) and the one before it a
letter, so the number is that digit alone; ``new_pseudonym`` picks its parity so the study's AB and
BA orders stay balanced.

``check_pseudonymous`` is the check an id gets where a participant is made (``manami participants
add --id``, ``manami experiment run`` for someone new, ``answer``, ``import``): an id that looks like
a name (``services.common.personal_data.looks_like_name``) is refused unless the experimenter says
``--allow-id``.
"""

from __future__ import annotations

import random
import re
import secrets
from collections.abc import Iterable

from services.common.personal_data import looks_like_name

PREFIX = "P-"
#: no vowels nor Y (no words), none of 0 1 I L O U (no misreading)
CHARACTERS = "23456789BCDFGHJKMNPQRSTVWXZ"
LETTERS = "".join(c for c in CHARACTERS if c.isalpha())
ODD_DIGITS, EVEN_DIGITS = "3579", "2468"
PSEUDONYM = re.compile(rf"^{PREFIX}[{CHARACTERS}]{{2}}[{LETTERS}][2-9]$")


def new_pseudonym(taken: Iterable[str], orders: Iterable[str], choice: random.Random | None = None) -> str:
    """A random pseudonym not in ``taken`` whose number gives the order the study has fewer of
    (``orders``: each participant's ``AB`` or ``BA``; AB first when they are even)."""
    pick = choice or secrets.SystemRandom()
    counted = list(orders)
    digits = ODD_DIGITS if counted.count("AB") <= counted.count("BA") else EVEN_DIGITS
    used = set(taken)
    while True:  # 27 * 27 * 19 * 4 = 55404 of each parity: a clash is rare
        code = "".join(pick.choice(CHARACTERS) for _ in range(2)) + pick.choice(LETTERS) + pick.choice(digits)
        if PREFIX + code not in used:
            return PREFIX + code


def check_pseudonymous(participant: str, allow_id: bool = False) -> str:
    """``participant``, unless it looks like a name and ``allow_id`` is not given: ValueError then."""
    word = looks_like_name(participant)
    if word is not None and not allow_id:
        raise ValueError(
            f"participant id {participant!r} looks like a name ({word!r}): use a pseudonym "
            f"(`manami participants add --study DIR` makes one, e.g. P-7KQ3), or pass --allow-id "
            f"if the id is a code that says nothing about the child"
        )
    return participant
