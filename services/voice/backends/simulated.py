"""A null-sink speaker: saying takes ``seconds_per_word`` a word (0: at once) and is remembered."""

from __future__ import annotations

import time
from collections import deque
from typing import ClassVar

import msgspec

from protocol.catalogue import Action
from services.common.options import BackendOptions, NotNegative

#: how many of the last actions ``said`` keeps
REMEMBERED = 1000


class SimulatedSpeakerOptions(BackendOptions, frozen=True):
    #: seconds a word takes (0: at once)
    seconds_per_word: NotNegative = 0.0


class SimulatedSpeaker:
    Options: ClassVar[type[msgspec.Struct]] = SimulatedSpeakerOptions

    def __init__(self, options: SimulatedSpeakerOptions) -> None:
        self.seconds_per_word = options.seconds_per_word
        self.said: deque[str] = deque(maxlen=REMEMBERED)  # the last ones, for tests: a long run must not grow

    @property
    def instant(self) -> bool:
        """Saying takes no time: the service may say it on Zenoh's thread."""
        return not self.seconds_per_word

    def __enter__(self) -> SimulatedSpeaker:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def say(self, action: Action) -> None:
        if self.seconds_per_word:
            time.sleep(self.seconds_per_word * len(action.words.split()))
        self.said.append(action.id)
