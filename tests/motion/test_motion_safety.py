"""Actuator safety for real: the motion service on gpiozero's MockPWMPin in its own process.

The pose it reports (``motion/pose``) is read back from the pins' pulse widths by gpiozero in the
motion process, so "at rest" below means both servos are given their 0-degree pulse again.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator

import pytest

from protocol import keys
from protocol.bus import BusSettings, TypedPublisher, open_session
from protocol.catalogue import Motion, load_catalogue
from protocol.codec import decode_checked, decode_json
from protocol.messages import ActionCommand, ActuatorDone, ArmsPose, ServiceStatus
from services.testing import TestRobot, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.process]
ACTIONS = {action.motion: action for action in load_catalogue().actions}


class Bus:
    """The test's own session: sends action commands, hears done reports and poses, asks for the pose."""

    def __init__(self, robot: TestRobot) -> None:
        self.robot = robot.id
        self.session = open_session(BusSettings(connect=(robot.endpoint,)))
        self.actions = TypedPublisher(self.session, keys.action(robot.id))
        self.lock = threading.Lock()
        self.done: list[ActuatorDone] = []
        self.poses: list[tuple[float, ArmsPose]] = []
        self._subscribers = [
            self.session.declare_subscriber(keys.done(robot.id, "motion"), self._on(ActuatorDone, self.done)),
            self.session.declare_subscriber(keys.pose(robot.id), self._on(ArmsPose, self.poses, stamp=True)),
        ]

    def _on(self, kind, into, stamp=False):
        def callback(sample) -> None:
            message = decode_checked(sample.payload.to_bytes(), kind)
            with self.lock:
                into.append((time.monotonic(), message) if stamp else message)

        return callback

    def command(self, step: int, motion: Motion) -> float:
        action = ACTIONS[motion]
        self.actions.put(ActionCommand(robot=self.robot, step=step, category=0, action=action))
        return time.monotonic()

    def pose_now(self) -> ArmsPose | None:
        for reply in self.session.get(keys.pose(self.robot), timeout=2.0):
            if reply.ok is not None:
                return decode_checked(reply.ok.payload.to_bytes(), ArmsPose)
        return None

    def pose_after(self, since: float, reason: str) -> tuple[float, ArmsPose] | None:
        with self.lock:
            return next(((t, p) for t, p in self.poses if t >= since and p.reason.startswith(reason)), None)

    def done_for(self, step: int) -> ActuatorDone | None:
        with self.lock:
            return next((d for d in self.done if d.step == step), None)

    def wait_matched(self) -> None:
        wait_until(lambda: self.actions.matched, 10, "motion to subscribe to the action commands")

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.session.close()


@pytest.fixture
def bus(robot: TestRobot) -> Iterator[Bus]:
    robot.env.update(GPIOZERO_PIN_FACTORY="mock", GPIOZERO_MOCK_PIN_CLASS="mockpwmpin")
    test_bus = Bus(robot)
    try:
        yield test_bus
    finally:
        test_bus.close()


def start_motion(robot: TestRobot, beat_seconds: float, **overrides):
    return robot.start("motion", motion__backend="hardware", motion__options__beat_seconds=beat_seconds, **overrides)


def moving(bus: Bus) -> ArmsPose:
    # within the 8 beats of a dance at 1 s a beat: twice in full-suite runs the first pose came after 5 s
    return wait_until(lambda: (p := bus.pose_now()) is not None and not p.at_rest and p, 8, "the arms to move")


def test_a_pose_beyond_the_limits_is_refused_on_the_bus_counted_and_the_service_goes_on(robot, bus) -> None:
    motion = start_motion(robot, 0.0, motion__options__highest_angle=120.0)
    bus.wait_matched()
    bus.command(1, Motion.WAVE_BOTH)  # waves at 150 degrees
    refused = wait_until(lambda: bus.done_for(1), 10, "the done report of step 1")
    assert not refused.ok
    assert refused.error == "motion: left arm to 150 degrees refused: limits are 0.0..120.0"
    bus.command(2, Motion.NOD)  # 35 degrees: within the limits
    assert wait_until(lambda: bus.done_for(2), 10, "the done report of step 2").ok
    status = decode_json(robot.manami("status", "motion", "--json").stdout, ServiceStatus)
    assert (status.failed, status.step) == (1, 2)
    assert bus.pose_now() == ArmsPose(robot=robot.id, step=2, left=0.0, right=0.0, at_rest=True, reason="query")
    assert motion.running()


def test_a_killed_learner_sends_the_arms_to_rest_at_once(robot, bus) -> None:
    start_motion(robot, 1.0)  # the shortest motion then takes 4 s
    learner = robot.start("learner", learner__wait_for=["motion"], learner__deadlines__actuators=30.0)
    pose = moving(bus)
    assert pose.step == 1
    killed = time.monotonic()  # before the kill: the rest pose can arrive before kill() has reaped the process
    learner.kill()
    at, rest = wait_until(lambda: bus.pose_after(killed, "learner lost"), 5, "the arms to rest without the learner")
    assert rest.at_rest and (rest.left, rest.right) == (0.0, 0.0)
    assert at - killed < 1.5, at - killed  # the liveliness token goes with the process; the motion is cut short
    assert bus.pose_now().at_rest


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stopped_motion_service_rests_the_arms_before_it_exits(robot, bus, signum) -> None:
    motion = start_motion(robot, 1.0)
    bus.wait_matched()
    bus.command(1, Motion.WAVE_BOTH)  # about 10 s of dancing
    moving(bus)
    stopped = time.monotonic()
    motion.signal(signum)
    at, rest = wait_until(lambda: bus.pose_after(stopped, "stopping"), 5, "the arms to rest on stopping")
    assert rest.at_rest and rest.step == 1 and at - stopped < 1.5
    wait_until(lambda: not motion.running(), 5, "motion to exit")
    assert motion.popen.returncode == 0


def test_the_arms_rest_after_the_idle_time_even_mid_motion(robot, bus) -> None:
    start_motion(robot, 1.0, motion__idle_rest=1.0)
    bus.wait_matched()
    sent = bus.command(1, Motion.WAVE_BOTH)
    moving(bus)
    at, rest = wait_until(lambda: bus.pose_after(sent, "no action command"), 5, "the idle rest")
    assert rest.at_rest and rest.reason == "no action command for 1 s"
    assert 1.0 <= at - sent < 2.5, at - sent  # the dance alone would have taken 10 s
    done = wait_until(lambda: bus.done_for(1), 5, "the done report")
    assert (done.ok, done.error) == (False, "motion: step 1 cut short: no action command for 1 s")


def test_a_flood_of_commands_performs_the_newest_not_a_backlog(robot, bus) -> None:
    robot.start("motion", motion__options__seconds_per_motion=0.3)  # simulated arms
    bus.wait_matched()
    for step in range(1, 51):
        bus.command(step, Motion.NOD)
    wait_until(lambda: bus.done_for(50), 10, "the newest command to be done")

    def accounted() -> tuple[ServiceStatus, list[int]] | None:  # each command performed or counted stale
        status = decode_json(robot.manami("status", "motion", "--json").stdout, ServiceStatus)
        with bus.lock:
            steps = [d.step for d in bus.done]
        return (status, steps) if status.stale + len(steps) >= 50 else None

    status, steps = wait_until(accounted, 10, "every command done or counted stale", interval=0.2)
    assert steps[-1] == 50 and len(steps) <= 5, steps  # 50 commands would be 15 s of motions
    assert status.stale == 50 - len(steps)


@pytest.mark.parametrize("command", ["rest", "stop"])
def test_an_operators_rest_or_stop_sends_the_arms_to_rest_mid_motion(robot, bus, command) -> None:
    start_motion(robot, 1.0)
    bus.wait_matched()
    bus.command(1, Motion.WAVE_BOTH)  # about 10 s of dancing
    moving(bus)
    sent = time.monotonic()
    robot.inject(f'hold = 0\n[[message]]\nkey = "control/command"\ntype = "control"\ncommand = "{command}"\n')
    _, rest = wait_until(lambda: bus.pose_after(sent, f"operator {command}"), 5, "the arms to rest")
    assert rest.at_rest and (rest.left, rest.right) == (0.0, 0.0)
    done = wait_until(lambda: bus.done_for(1), 5, "the done report")
    assert (done.ok, done.error) == (False, f"motion: step 1 cut short: operator {command}")
