"""What a study's sessions, its questionnaire and its erasure share: the paper's two parts, and what a
participant id may be (a folder name of the study)."""

from __future__ import annotations

import re

#: the paper's parts: A with FRAC-Q-learning, B with traditional Q-learning (the default design; a
#: study may give its parts any two registered algorithms, kept in each participant's session.json)
PARTS: dict[str, str] = {"A": "frac", "B": "q"}
PARTICIPANT_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")


class ParticipantIdError(ValueError):
    """A participant id that cannot name a participant's folder."""


def check_participant(participant: str) -> str:
    if not PARTICIPANT_ID.match(participant):
        raise ParticipantIdError(f"participant id {participant!r} must be 1-32 letters, digits, '-' or '_' (e.g. P03)")
    return participant
