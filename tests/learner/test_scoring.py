"""Every scoring rule at its boundaries (docs/design.md "Learner", the paper's section 2.1.4)."""

import math

import pytest

from protocol.messages import Emotion
from services.learner.scoring import (
    distance_score,
    emotion_score,
    estimate_state,
    reward_for,
    state_from_score,
    talk_score,
)


@pytest.mark.parametrize(
    ("seconds", "score"),
    [(0, 0), (3, 0), (5.99, 0), (6, 1), (9, 1), (9.01, 2), (12, 2), (None, 0)],
)
def test_talk_score(seconds, score):
    assert talk_score(seconds) == score


@pytest.mark.parametrize(
    ("cm", "score"),
    [(10, 2), (20, 2), (20.5, 1), (30, 1), (39.9, 1), (40, 0), (100, 0), (100.1, -2), (150, -2), (None, 0)],
)
def test_distance_score(cm, score):
    assert distance_score(cm) == score


@pytest.mark.parametrize(
    ("label", "score"),
    [
        ("angry", -2),
        ("sad", -2),
        ("fear", -2),
        ("disgust", -1),
        ("no_face", 0),
        ("neutral", 1),
        ("surprise", 1),
        ("happy", 2),
        (None, 0),
    ],
)
def test_emotion_score(label, score):
    assert emotion_score(label) == score
    if label is not None:
        assert emotion_score(Emotion(label)) == score


def test_all_eight_emotions_are_scored():
    assert len(Emotion) == 8


def test_unknown_emotion_is_named():
    with pytest.raises(ValueError, match="'bored'"):
        emotion_score("bored")


@pytest.mark.parametrize(
    ("score", "state"),
    [(-6, 0), (-1, 0), (-0.5, 0), (0, 1), (0.5, 1), (1, 2), (2, 2), (2.99, 2), (3, 3), (6, 3)],
)
def test_state_from_score(score, state):
    assert state_from_score(score) == state


@pytest.mark.parametrize(
    ("talk", "distance", "emotion", "state"),
    [
        (0, 150, "angry", 0),  # 0 - 2 - 2 = -4
        (0, 50, "no_face", 1),  # 0 + 0 + 0 = 0
        (6, 50, "no_face", 2),  # 1 + 0 + 0 = 1
        (3, 30, "neutral", 2),  # 0 + 1 + 1 = 2
        (12, 20, "happy", 3),  # 2 + 2 + 2 = 6
        (9, 100, "happy", 3),  # 1 + 0 + 2 = 3
        (12, 101, "disgust", 0),  # 2 - 2 - 1 = -1
        (None, None, None, 1),  # every sensor missed its deadline: neutral
    ],
)
def test_estimate_state(talk, distance, emotion, state):
    assert estimate_state(talk, distance, emotion) == state


@pytest.mark.parametrize(("state", "reward"), [(0, -10), (1, -5), (2, 5), (3, 10)])
def test_reward_for(state, reward):
    assert reward_for(state) == reward


@pytest.mark.parametrize("state", [-1, 4])
def test_reward_for_rejects_unknown_state(state):
    with pytest.raises(ValueError, match="outside 0..3"):
        reward_for(state)


@pytest.mark.parametrize("bad", [math.nan, -1.0])
def test_impossible_readings_are_refused(bad):
    # NaN compares false everywhere: unchecked, it would score as "very close" (+2)
    with pytest.raises(ValueError, match="distance_cm"):
        distance_score(bad)
    with pytest.raises(ValueError, match="talk_seconds"):
        talk_score(bad)
