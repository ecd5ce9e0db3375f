"""Talk length in 3 s windows (services.audio.talk), on signals whose levels are known exactly.

Square waves of amplitude A have an RMS level of exactly A, so every threshold and window below is
computed by hand: ambient +-50 gives threshold max(100, 4 x 50) = 200; talk is +-1000.
"""

import numpy as np
import pytest

from services.audio.talk import (
    EnergyDetector,
    TalkEnd,
    TalkMeter,
    TalkRule,
    measure_talk,
    talk_from_labels,
    threshold_from_ambient,
)
from services.common.options import OptionError

RATE = 16000
RULE = TalkRule(sample_rate=RATE)


def energy(threshold: float = 200.0, frame_length: int = RULE.frame_length) -> EnergyDetector:
    return EnergyDetector(threshold, frame_length)


def square(amplitude: int, seconds: float) -> np.ndarray:
    n = int(round(seconds * RATE))
    return np.where(np.arange(n) % 2 == 0, amplitude, -amplitude).astype(np.int16)


def talk_then_ambient(talk: float, total: float = 80.0) -> np.ndarray:
    return np.concatenate((square(1000, talk), square(50, total - talk)))


def test_threshold_is_factor_times_ambient_level():
    assert threshold_from_ambient(square(50, 2.0), RULE) == pytest.approx(200.0)


def test_threshold_never_below_the_floor():
    assert threshold_from_ambient(np.zeros(RATE, dtype=np.int16), RULE) == 100.0


def test_threshold_takes_the_loud_end_of_the_ambient_sound():
    # 90% at level 10, 10% at level 100: the 95th percentile is 100, so 4 x 100
    ambient = np.concatenate((square(10, 1.8), square(100, 0.2)))
    assert threshold_from_ambient(ambient, RULE) == pytest.approx(400.0)


def test_calibration_needs_at_least_one_frame():
    with pytest.raises(ValueError, match="calibration needs"):
        threshold_from_ambient(np.zeros(10, dtype=np.int16), RULE)


@pytest.mark.parametrize(
    ("talk", "expected"),
    [
        (0.0, 0.0),  # silent first window: the person never talked
        (0.2, 0.0),  # a cough: 0.2 s < min_voiced 0.3 s
        (2.9, 3.0),  # one window
        (4.0, 6.0),  # [3, 6) has 1 s of talk
        (6.2, 6.0),  # [6, 9) has 0.2 s: not talk
        (6.4, 9.0),  # [6, 9) has 0.4 s: talk
        (9.5, 12.0),
        (75.0, 60.0),  # the maximum
    ],
)
def test_talk_windows(talk, expected):
    assert measure_talk(talk_then_ambient(talk), energy(), RULE) == expected


@pytest.mark.parametrize("chunk", [1, 7, 320, 1600, 48000, 10**6])
def test_chunk_size_does_not_change_the_result(chunk):
    samples = talk_then_ambient(7.0)
    meter = TalkMeter(energy(), RULE)
    for start in range(0, len(samples), chunk):
        if meter.feed(samples[start : start + chunk]):
            break
    assert meter.talk_seconds == 9.0
    assert meter.end is TalkEnd.SILENCE
    # it stops at the end of the first silent window, [9, 12)
    assert meter.seconds_heard >= 12.0
    assert meter.seconds_heard < 12.0 + chunk / RATE + 0.02


@pytest.mark.parametrize(
    ("talk", "expected"),
    [
        # frames of 512 samples (Silero's 32 ms) do not tile a 3 s window (48000 samples = 93.75 frames);
        # the frame over the boundary counts in each window for its samples. 3.3 s of talk: frames up to
        # sample 53248 are voiced (the last holds 64 loud samples: RMS 356 > 200), 5248 samples (0.328 s)
        # of window 2: talk
        (3.3, 6.0),
        # 3.25 s: voiced up to sample 52224 (288 loud samples in the last frame), 4224 (0.264 s) of window 2
        (3.25, 3.0),
    ],
)
def test_a_frame_over_a_window_boundary_counts_in_both(talk, expected):
    assert measure_talk(talk_then_ambient(talk), energy(frame_length=512), RULE) == expected


def test_talk_through_the_maximum_ends_there():
    meter = TalkMeter(energy(), TalkRule(sample_rate=RATE, max_seconds=9.0))
    assert meter.feed(square(1000, 20.0))
    assert (meter.talk_seconds, meter.end) == (9.0, TalkEnd.MAXIMUM)


def test_feeding_after_the_end_changes_nothing():
    meter = TalkMeter(energy(), RULE)
    assert meter.feed(square(50, 3.0))
    assert meter.feed(square(1000, 10.0))
    assert meter.talk_seconds == 0.0


@pytest.mark.parametrize(
    ("options", "option"),
    [
        ({"window_seconds": 0}, "window_seconds"),
        ({"max_seconds": 2.0}, "max_seconds"),
        ({"min_voiced_seconds": 4.0}, "min_voiced_seconds"),
        ({"threshold_factor": -1}, "threshold_factor"),
        ({"frame_seconds": 0.00001}, "frame_seconds"),
    ],
)
def test_bad_rule_names_the_option(options, option):
    with pytest.raises(OptionError, match=option):
        TalkRule(**options)


@pytest.mark.parametrize(
    ("turns", "start", "expected"),
    [
        ([(0.0, 0.29)], 0.0, 0.0),  # under 0.3 s of speech: no talk
        ([(0.0, 0.3)], 0.0, 3.0),  # 0.3 s: one window, the next has none
        ([(2.8, 3.1)], 0.0, 0.0),  # 0.2 s in the first window, 0.1 s in the second: neither is talk
        ([(0.0, 1.0), (0.5, 2.0), (1.9, 2.0)], 0.0, 3.0),  # overlapping turns count once
        ([(4.0, 9.5)], 3.5, 6.0),  # from 3.5 s: [3.5, 6.5) and [6.5, 9.5) talk, [9.5, 12.5) none
        ([(0.0, 100.0)], 0.0, 60.0),  # talked through max_seconds
    ],
)
def test_talk_from_labels_counts_the_papers_windows_by_hand(turns, start, expected) -> None:
    assert talk_from_labels(turns, start, TalkRule()) == expected
