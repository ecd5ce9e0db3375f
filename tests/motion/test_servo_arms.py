"""The servo arms on gpiozero's ``MockPWMPin``, which records every duty cycle set on the pin.

Pulse widths are worked out by hand for an SG-90 (0.5 ms at 0 degrees of travel, 2.4 ms at 180,
20 ms frame): the right arm's pulse is 0.5 + a x 1.9 / 180 ms for an arm angle a; the left servo is
mounted mirrored, so its pulse is 2.4 - a x 1.9 / 180 ms.
"""

import threading
import time

import pytest
from gpiozero.pins.mock import MockFactory, MockPWMPin

from protocol.catalogue import Motion, load_catalogue
from services.common.options import OptionError, read_options
from services.motion.backends.hardware import ServoOptions, AngleRefused, ServoArms

LEFT, RIGHT = 12, 13
# arm angle -> (right pulse, left pulse) in ms
PULSE = {
    0: (0.5, 2.4),
    10: (0.6056, 2.2944),
    20: (0.7111, 2.1889),
    35: (0.8694, 2.0306),
    70: (1.2389, 1.6611),
    110: (1.6611, 1.2389),
    150: (2.0833, 0.8167),
    160: (2.1889, 0.7111),
}


def right(*angles):
    return [PULSE[a][0] for a in angles]


def left(*angles):
    return [PULSE[a][1] for a in angles]


@pytest.fixture
def factory():
    factory = MockFactory(pin_class=MockPWMPin)
    yield factory
    factory.reset()


def pulses(pin) -> list[float]:
    """Pulse widths in ms the pin was given, in order (the mock records changes only)."""
    return [round(state.state * 20.0, 4) for state in pin.states if state.state]


def arms(factory, **options) -> ServoArms:
    return ServoArms(
        ServoOptions(**{"left_pin": LEFT, "right_pin": RIGHT, "beat_seconds": 0.0, **options}), pin_factory=factory
    )


@pytest.mark.parametrize(
    ("motion", "left_pulses", "right_pulses"),
    [
        (Motion.WAVE_RIGHT, left(0), right(0, 150, 110, 150, 110, 150, 110, 150, 0)),
        (Motion.WAVE_LEFT, left(0, 150, 110, 150, 110, 150, 110, 150, 0), right(0)),
        (
            Motion.WAVE_BOTH,
            left(0, 150, 110, 150, 110, 150, 110, 150, 0),
            right(0, 150, 110, 150, 110, 150, 110, 150, 0),
        ),
        (Motion.RAISE_BOTH, left(0, 160, 0), right(0, 160, 0)),
        (Motion.FLAP, left(0, 70, 20, 70, 20, 70, 20, 70, 20, 0), right(0, 70, 20, 70, 20, 70, 20, 70, 20, 0)),
        (Motion.NOD, left(0, 35, 10, 35, 10, 0), right(0, 35, 10, 35, 10, 0)),
    ],
)
def test_pulse_widths_of_each_motion(factory, motion, left_pulses, right_pulses):
    with arms(factory) as robot:
        robot.perform(motion)
        assert pulses(factory.pin(LEFT)) == left_pulses
        assert pulses(factory.pin(RIGHT)) == right_pulses
    # on exit the arms are at rest, then the pulses stop
    assert factory.pin(LEFT).state == 0 and factory.pin(RIGHT).state == 0
    assert factory.pin(LEFT).frequency is None


def test_every_motion_of_the_catalogue_can_be_performed(factory):
    with arms(factory) as robot:
        for motion in sorted({action.motion for action in load_catalogue().actions}):
            robot.perform(motion)
            assert pulses(factory.pin(RIGHT))[-1] == PULSE[0][0]


def test_a_motion_beyond_the_limits_is_refused_and_nothing_moves(factory):
    with arms(factory, highest_angle=120) as robot:
        before = (list(factory.pin(LEFT).states), list(factory.pin(RIGHT).states))
        with pytest.raises(AngleRefused, match=r"right arm to 150 degrees refused: limits are 0.0..120.0"):
            robot.perform(Motion.WAVE_RIGHT)
        assert (factory.pin(LEFT).states, factory.pin(RIGHT).states) == before
        robot.perform(Motion.NOD)  # within the limits: still works


def test_a_pose_outside_the_limits_is_never_sent(factory):
    with arms(factory) as robot:
        robot.pose(45, 90)
        with pytest.raises(AngleRefused, match="left arm to -10"):
            robot.pose(-10, 90)
        with pytest.raises(AngleRefused, match="right arm to 170"):
            robot.pose(0, 170)
        assert round(factory.pin(LEFT).state * 20, 4) == round(2.4 - 45 * 1.9 / 180, 4)
        assert round(factory.pin(RIGHT).state * 20, 4) == round(0.5 + 90 * 1.9 / 180, 4)


def test_unknown_motion_is_refused(factory):
    with arms(factory) as robot, pytest.raises(ValueError, match="unknown motion 'moonwalk'"):
        robot.perform("moonwalk")


def test_the_tempo_sets_how_long_a_motion_takes(factory):
    with arms(factory, beat_seconds=0.05) as robot:
        start = time.monotonic()
        robot.perform(Motion.RAISE_BOTH)  # 3 beats up, 1 beat at rest
        assert 0.2 <= time.monotonic() - start < 0.6


def test_stop_cuts_a_motion_short_and_exit_rests_the_arms(factory):
    with arms(factory, beat_seconds=0.5) as robot:
        threading.Timer(0.2, robot.stop).start()
        start = time.monotonic()
        robot.perform(Motion.WAVE_BOTH)  # 9 poses x 0.5 s if not stopped
        assert time.monotonic() - start < 1.0
    assert pulses(factory.pin(RIGHT))[-1] == PULSE[0][0]


@pytest.mark.parametrize(
    ("options", "option"),
    [
        ({"left_pin": 5, "right_pin": 5}, "left_pin"),
        ({"highest_angle": 200}, "highest_angle"),
        ({"lowest_angle": 10}, "rest angle"),
        ({"min_pulse_ms": 3.0}, "min_pulse_ms"),
        ({"beat_seconds": -1}, "beat_seconds"),
    ],
)
def test_bad_options_are_named(options, option):
    with pytest.raises(OptionError, match=option):
        ServoArms(read_options("motion", ServoOptions, options))
