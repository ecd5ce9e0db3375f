"""Typed messages. Every message is a frozen, tagged ``msgspec.Struct``.

Schema evolution: append fields with defaults; never change an existing field's type.
"""

from __future__ import annotations

import enum

import msgspec


class Emotion(enum.StrEnum):
    """Facial emotion labels as DeepFace names them, plus ``no_face`` for "not detected"."""

    ANGRY = "angry"
    SAD = "sad"
    FEAR = "fear"
    DISGUST = "disgust"
    NO_FACE = "no_face"
    NEUTRAL = "neutral"
    SURPRISE = "surprise"
    HAPPY = "happy"


EMOTIONS: tuple[Emotion, ...] = tuple(Emotion)

SCHEMA_VERSION = 1


class Message(msgspec.Struct, frozen=True, tag_field="type", kw_only=True, forbid_unknown_fields=False):
    """Base of every bus message: the tag names the type, ``schema`` its version."""

    schema: int = SCHEMA_VERSION


class StepRecord(Message, frozen=True, tag="step"):
    """Everything that happened in one interaction step (log line, monitor, replay)."""

    robot: str
    algorithm: str
    step: int
    state: int
    category: int
    action: str
    talk_seconds: float | None
    distance_cm: float | None
    emotion: Emotion | None
    score: float
    next_state: int
    reward: float
    forgot: bool
    degraded: bool
    time: float
    degraded_sensors: tuple[str, ...] = ()
