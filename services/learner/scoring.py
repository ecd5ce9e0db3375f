"""Scores, state and reward: the paper's section 2.1.4 and 2.1.5 as docs/design.md reads them.

Each sensor's term is in the sensor table (protocol/sensors.py, re-exported here); a missing
reading (``None``: the sensor missed its deadline) gives its neutral term, 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from protocol.messages import Emotion
from protocol.sensors import EMOTION_SCORES, SENSORS, SensorTable, distance_score, emotion_score, talk_score

NEGATIVE, NEUTRAL, POSITIVE, VERY_POSITIVE = 0, 1, 2, 3
N_STATES = 4
INITIAL_STATE = NEUTRAL
STATE_NAMES: tuple[str, ...] = ("negative", "neutral", "positive", "very positive")

#: reward for S_{t+1} = 0, 1, 2, 3
REWARDS: tuple[float, float, float, float] = (-10.0, -5.0, 5.0, 10.0)


def total_score(talk_seconds: float | None, distance_cm: float | None, emotion: Emotion | str | None) -> int:
    """s, the sum of the three terms."""
    return talk_score(talk_seconds) + distance_score(distance_cm) + emotion_score(emotion)


def score_readings(values: Mapping[str, Any], sensors: SensorTable = SENSORS) -> int:
    """s for any sensor table: the sum of each sensor's term (a missing one: its neutral term)."""
    return sensors.score(values)


__all__ = [
    "EMOTION_SCORES",
    "INITIAL_STATE",
    "NEGATIVE",
    "NEUTRAL",
    "N_STATES",
    "POSITIVE",
    "REWARDS",
    "STATE_NAMES",
    "VERY_POSITIVE",
    "distance_score",
    "emotion_score",
    "estimate_state",
    "reward_for",
    "score_readings",
    "state_from_score",
    "talk_score",
    "total_score",
]


def state_from_score(score: float) -> int:
    """s < 0: 0; 0 <= s < 1: 1; 1 <= s < 3: 2; s >= 3: 3."""
    if score < 0:
        return NEGATIVE
    if score < 1:
        return NEUTRAL
    if score < 3:
        return POSITIVE
    return VERY_POSITIVE


def estimate_state(talk_seconds: float | None, distance_cm: float | None, emotion: Emotion | str | None) -> int:
    """S_{t+1} from the three raw readings."""
    return state_from_score(total_score(talk_seconds, distance_cm, emotion))


def reward_for(state: int, rewards: tuple[float, ...] = REWARDS) -> float:
    """r_{t+1} for S_{t+1}: -10, -5, +5, +10."""
    if not 0 <= state < len(rewards):
        raise ValueError(f"state {state!r} is outside 0..{len(rewards) - 1}")
    return rewards[state]
