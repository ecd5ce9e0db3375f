"""Whether the person is there, from the readings: the rule that pauses the learner when nobody is.

A step learns what a person answered; with nobody in front of the robot its readings are an empty
room's (no face, nothing in range, no talk: s = 0 or less, a reward of -5 or -10), and learning them
teaches the learner that every action is disliked. So:

- a step in which every sensor gave no reading is nobody there at once (nothing was sensed at all);
- a step with no face (emotion ``no_face`` or no reading), nothing in range (no distance, or one at
  or beyond ``beyond_cm``: the range sensor's "nothing there") and no talk is an empty step; after
  ``after`` of them in a row nobody is there (a child may look away for a step or two: those steps
  are learned as they are).

The step that finds nobody there is not learned; the learner waits (its cycle's AWAY phase) and asks
the sensors that can see a person (``PROBED``) again and again, with no action, until one sees a
face or something in range (``shows_someone``). ``after = 0`` turns the rule off.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from protocol.messages import Emotion

__all__ = ["PROBED", "Presence", "shows_someone"]

#: the sensors asked while nobody is there: the ones that see a person come back
PROBED: tuple[str, ...] = ("distance", "emotion")
#: the HC-SR04's range: it reports anything farther as this (range's max_distance_cm)
BEYOND_CM = 400.0


def shows_someone(sensor: str, value: Any, beyond_cm: float = BEYOND_CM) -> bool:
    """Whether one reading shows a person: a face, something in range, or talk."""
    if value is None:
        return False
    if sensor == "emotion":
        return Emotion(value) is not Emotion.NO_FACE
    if sensor == "distance":
        return float(value) < beyond_cm
    if sensor == "talk":
        return float(value) > 0.0
    return False  # a sensor added to the table says nothing of presence


class Presence:
    """Counts the empty steps in a row; ``step`` says when nobody is there."""

    def __init__(self, after: int = 3, beyond_cm: float = BEYOND_CM) -> None:
        if after < 0 or not beyond_cm > 0:
            raise ValueError(f"presence: after ({after}) must be 0 or more and beyond_cm ({beyond_cm}) above 0")
        self.after = after
        self.beyond_cm = beyond_cm
        self.empty = 0  # empty steps in a row, the last one included

    @property
    def enabled(self) -> bool:
        return self.after > 0

    def shows_someone(self, sensor: str, value: Any) -> bool:
        return shows_someone(sensor, value, self.beyond_cm)

    def step(self, values: Mapping[str, Any]) -> str | None:
        """After a step's readings (sensor -> value, ``None``: no reading): why nobody is there (the
        step is not learned, the learner waits), else ``None``."""
        if not self.enabled:
            return None
        if all(value is None for value in values.values()):
            self.empty += 1
            return "every sensor gave no reading"
        if any(self.shows_someone(sensor, value) for sensor, value in values.items()):
            self.empty = 0
            return None
        self.empty += 1
        if self.empty >= self.after:
            return f"no face, nothing in range and no talk for {self.empty} steps"
        return None

    def back(self) -> None:
        """Someone is there again: the count starts over."""
        self.empty = 0
