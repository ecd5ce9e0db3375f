"""Scores, state and reward: the paper's section 2.1.4 and 2.1.5 as DESIGN.md reads them.

A missing reading (``None``: the sensor missed its deadline) gives its neutral term, 0.
"""

from __future__ import annotations

from protocol.messages import Emotion

NEGATIVE, NEUTRAL, POSITIVE, VERY_POSITIVE = 0, 1, 2, 3
N_STATES = 4
INITIAL_STATE = NEUTRAL
STATE_NAMES: tuple[str, ...] = ("negative", "neutral", "positive", "very positive")

EMOTION_SCORES: dict[Emotion, int] = {
    Emotion.ANGRY: -2,
    Emotion.SAD: -2,
    Emotion.FEAR: -2,
    Emotion.DISGUST: -1,
    Emotion.NO_FACE: 0,
    Emotion.NEUTRAL: 1,
    Emotion.SURPRISE: 1,
    Emotion.HAPPY: 2,
}

#: reward for S_{t+1} = 0, 1, 2, 3
REWARDS: tuple[float, ...] = (-10.0, -5.0, 5.0, 10.0)


def talk_score(talk_seconds: float | None) -> int:
    """L < 6 s: 0; 6 <= L <= 9: +1; L > 9: +2."""
    if talk_seconds is None:
        return 0
    if not talk_seconds >= 0.0:  # also catches NaN
        raise ValueError(f"talk_seconds {talk_seconds!r} is not a length of time >= 0")
    if talk_seconds < 6.0:
        return 0
    if talk_seconds <= 9.0:
        return 1
    return 2


def distance_score(distance_cm: float | None) -> int:
    """d > 100: -2; 40 <= d <= 100: 0; 20 < d < 40: +1; d <= 20: +2."""
    if distance_cm is None:
        return 0
    if not distance_cm >= 0.0:  # also catches NaN
        raise ValueError(f"distance_cm {distance_cm!r} is not a distance >= 0")
    if distance_cm > 100.0:
        return -2
    if distance_cm >= 40.0:
        return 0
    if distance_cm > 20.0:
        return 1
    return 2


def emotion_score(emotion: Emotion | str | None) -> int:
    if emotion is None:
        return 0
    try:
        return EMOTION_SCORES[Emotion(emotion)]
    except ValueError:
        raise ValueError(f"unknown emotion label {emotion!r}; expected one of {[e.value for e in Emotion]}") from None


def total_score(talk_seconds: float | None, distance_cm: float | None, emotion: Emotion | str | None) -> int:
    """s, the sum of the three terms."""
    return talk_score(talk_seconds) + distance_score(distance_cm) + emotion_score(emotion)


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
