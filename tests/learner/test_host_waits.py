"""The learner host's sessions wait as the single-robot learner does (services/learner/service.py):
for their own robot's ``begin_with`` tokens before the first step, and in their cycle's AWAY phase
while their robot is away between steps; a session whose checkpoint cannot be written is stopped
alone, its log kept.

A real ``LearnerHost`` on a real ``FleetNode``, a client of a Zenoh router on loopback; the test
plays the robots over its own session (``BusRobots``: their tokens, and their answers step by step).
Scores by hand, docs/design.md: talk < 6 s 0, 6-9 s +1, > 9 s +2; distance > 100 cm -2, 40-100 cm 0,
<= 20 cm +2; sad -2, neutral +1, happy +2; the state of s: s < 0 0, 0 <= s < 1 1, 1 <= s < 3 2, s >= 3 3;
the reward of S_{t+1}: 0 -10, 2 +5, 3 +10.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from protocol import keys
from protocol.messages import ActuatorDone, ControlCommand, Emotion, EmotionReading, TalkReading
from protocol.services import SENSOR_SERVICES
from services.config import load_config
from services.common.fleet_node import FleetNode
from services.learner.cycle import Phase
from services.learner.host import LearnerHost
from services.testing import BusRobots, logged_steps, loopback_router, wait_until
from tests.bus.test_processes import assert_whole_log

pytestmark = pytest.mark.slow


@contextlib.contextmanager
def serving(endpoint: str, data: Path, robots: list[str], **learner: Any) -> Iterator[LearnerHost]:
    """A learner host serving ``robots`` (``learner``: its ``[learner]`` settings)."""
    overrides = {
        "robots": robots,
        "bus.mode": "client",
        "bus.connect": [endpoint],
        "learner.data": str(data),
        "learner.durable": False,
        "learner.quiet": True,
        **{f"learner.{name}": value for name, value in learner.items()},
    }
    config = load_config(environ={}, overrides=overrides)
    with FleetNode("learner", config) as node:
        host = LearnerHost(config, node)
        try:
            for robot in robots:
                host.add(robot)
            yield host
        finally:
            host.close()


def test_a_session_waits_for_its_robot_in_the_cycles_away_phase_and_takes_an_abandoned_step_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="services.learner.host")
    r = "r1"
    with loopback_router() as endpoint, BusRobots(endpoint) as robots:
        robots.up(r)
        with serving(endpoint, tmp_path, [r], steps=3, step_interval=1.5) as host:
            first = robots.answer_step(r, 1, (3.0, 150.0, Emotion.SAD))  # 0 -2 -2 = -4: S' 0, r -10
            robots.down(r, *SENSOR_SERVICES)  # before step 2 is due (1.5 s after step 1 began)
            assert (first.state, first.score, first.next_state, first.reward) == (1, -4.0, 0, -10.0)
            wait_until(
                lambda: f"robot {r}: waiting before step 2: no sensor is alive (audio, range, vision)" in caplog.text,
                10,
                "the session to wait for its robot",
            )
            assert host.sessions[r].cycle.phase is Phase.AWAY
            # fed while away, to the cycle: a reading for step 2 kept for it, two of step 1 stale
            robots.put(keys.reading(r, "talk"), TalkReading(robot=r, step=2, seconds=9.5))
            robots.put(keys.reading(r, "talk"), TalkReading(robot=r, step=1, seconds=6.0))
            robots.put(keys.done(r, "motion"), ActuatorDone(robot=r, step=1, service="motion"))
            wait_until(lambda: host.node.status(r).stale == 2, 10, "the two late messages counted stale")
            assert [a.step for a in robots.heard(r)[0]] == [1]  # nothing presented while it is away
            robots.up(r, *SENSOR_SERVICES)
            back = time.monotonic()  # step 2 begins once all three are up, step 3 1.5 s after step 2 began
            # talk is not asked: the reading kept while away is step 2's; +2 +2 +2 = 6: S' 3, r +10
            second = robots.answer_step(r, 2, (0.0, 18.0, Emotion.HAPPY), early=("talk",))
            assert (second.state, second.talk_seconds, second.score, second.next_state, second.reward) == (
                0,
                9.5,
                6.0,
                3,
                10.0,
            )
            assert f"robot {r}: the robot is back after" in caplog.text

            # away mid-step: step 3 presented, then every sensor gone; it is abandoned and taken again
            wait_until(lambda: len(robots.heard(r)[0]) == 3, 10, "step 3 presented")
            # not early: the begin timers the first two sensors' return set (RETURN_GRACE, 1 s) start nothing
            assert time.monotonic() - back > 1.4
            robots.down(r, *SENSOR_SERVICES)
            wait_until(lambda: f"robot {r}: waiting before step 3" in caplog.text, 10, "the wait before step 3")
            assert f"robot {r}: the robot went away during step 3; it will be taken again" in caplog.text
            robots.up(r, *SENSOR_SERVICES)
            wait_until(lambda: len(robots.heard(r)[0]) == 4, 10, "step 3 presented again")
            third = robots.answer_step(r, 3, (7.0, 50.0, Emotion.NEUTRAL))  # +1 0 +1 = 2: S' 2, r +5
            assert (third.state, third.score, third.next_state, third.reward) == (3, 2.0, 2, 5.0)
            abandoned, again = robots.heard(r)[0][2:]
            assert (abandoned.step, abandoned.category, abandoned.action.id) == (3, again.category, again.action.id)
            wait_until(host.finished, 10, "the session to end after its 3 steps")
            assert host.node.status(r).stale == 2
            assert [a.step for a in robots.heard(r)[0]] == [1, 2, 3, 3]
    records = logged_steps(tmp_path / r)
    assert_whole_log(records, 3)
    assert [(x.state, x.next_state, x.reward) for x in records] == [(1, 0, -10.0), (0, 3, 10.0), (3, 2, 5.0)]


def test_each_session_begins_when_its_own_avatar_page_connects_and_its_duration_counts_from_there(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="services.learner.host")
    first, second = "r1", "r2"
    with loopback_router() as endpoint, BusRobots(endpoint, answers=(7.0, 50.0, Emotion.NEUTRAL)) as robots:
        for robot in (first, second):
            robots.up(robot)
        with serving(
            endpoint, tmp_path, [first, second], begin_with=["avatar"], step_interval=0.5, duration=1.4
        ) as host:
            for robot in (first, second):
                wait_until(
                    lambda r=robot: (
                        f"robot {r}: waiting for a browser: open the avatar page "
                        "(the session begins when it connects)" in caplog.text
                    ),
                    10,
                    f"{robot}'s session to wait for its page",
                )
            opened = time.monotonic()
            robots.up(first, keys.AVATAR)
            wait_until(lambda: host.sessions[first].waiting == "done", 20, "the first session's 1.4 s")
            assert f"robot {first}: the avatar page is open; the session begins" in caplog.text
            assert robots.heard(second) == ([], [], [])  # its page is not open: nothing presented to it
            time.sleep(max(0.0, opened + 1.6 - time.monotonic()))  # longer than its duration since it opened
            connected = time.time()
            robots.up(second, keys.AVATAR)
            wait_until(host.finished, 20, "the second session's 1.4 s")
    for robot in (first, second):
        records = logged_steps(tmp_path / robot)
        assert_whole_log(records, 3)  # steps at 0, 0.5 and 1 s of its 1.4 s (a 4th at 1.5); +1 0 +1 = 2: S' 2, r +5
        assert [(x.state, x.next_state, x.reward) for x in records] == [(1, 2, 5.0), (2, 2, 5.0), (2, 2, 5.0)]
    assert logged_steps(tmp_path / second)[0].time > connected


def test_a_session_waiting_for_its_robot_or_paused_ends_at_its_duration_all_the_same(tmp_path: Path) -> None:
    away, paused = "r1", "r2"
    with loopback_router() as endpoint, BusRobots(endpoint, answers=(7.0, 50.0, Emotion.NEUTRAL)) as robots:
        robots.up(away, "motion", "voice")  # no sensor: the robot is away from the start
        robots.up(paused)
        with serving(endpoint, tmp_path, [away, paused], duration=1.0, step_interval=0.3, startup_timeout=0.1) as host:
            wait_until(lambda: robots.heard(paused)[2], 10, "the first step of the other robot")
            pause = ControlCommand(robot=paused, command="pause", source="test")
            robots.put(keys.control(paused), pause)  # heard before its step 2 is due, 0.3 s after step 1
            started = time.monotonic()
            wait_until(host.finished, 5, "both sessions to end at their 1 s")
            # at their durations (the first's after its 0.1 s start-up wait), with no step to notice it
            assert time.monotonic() - started < 1.5
            assert host.sessions[away].cycle.phase is Phase.AWAY and host.sessions[paused].cycle.paused
    assert logged_steps(tmp_path / away) == []
    assert [r.step for r in logged_steps(tmp_path / paused)] == [1]


def test_a_session_whose_checkpoint_cannot_be_written_is_stopped_alone_its_log_kept(tmp_path: Path) -> None:
    """The state's checkpoint is written after the step (``save_due``), outside the session's lock: a
    write that fails there stops that session as a failure inside it would, and no other."""
    with loopback_router() as endpoint, BusRobots(endpoint) as robots:
        robots.up("r1")
        robots.up("r2")
        with serving(endpoint, tmp_path, ["r1", "r2"], steps=3, checkpoint_seconds=0.0) as host:
            wait_until(lambda: robots.heard("r2")[0], 10, "r2's first action")
            state = host.sessions["r2"].store.checkpointer.path
            state.unlink(missing_ok=True)
            (state / "in-the-way").mkdir(parents=True)  # a rename cannot replace a directory that is not empty
            robots.answer_step("r2", 1, (7.0, 50.0, Emotion.NEUTRAL))
            wait_until(lambda: "r2" in host.failed, 10, "r2's session stopped")
            assert "Is a directory" in host.failed["r2"] and "r2" not in host.sessions
            # its token and keys gone, though its state's last save failed too; the failure is recorded
            # first (so discovery cannot reopen it), the keys go after that last save: waited for
            wait_until(lambda: host.node.robots == {"r1"}, 10, "r2's keys gone")
            for step in (1, 2, 3):
                robots.answer_step("r1", step, (7.0, 50.0, Emotion.NEUTRAL))
            wait_until(host.finished, 10, "r1's session to end after its 3 steps")
    assert [r.step for r in logged_steps(tmp_path / "r2")] == [1]  # the log, the truth, has the step
    assert_whole_log(logged_steps(tmp_path / "r1"), 3)


def test_a_session_that_finds_nobody_there_waits_probing_and_takes_that_step_again_once_a_face_is_seen(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """learner.away_after = 1: step 1 of an empty room is not learned; the session asks range and vision
    for step 0, with no action, until a face is seen; then step 1 again, learned."""
    caplog.set_level(logging.INFO, logger="services.learner.host")
    r = "r1"
    with loopback_router() as endpoint, BusRobots(endpoint) as robots:
        robots.up(r)
        with serving(endpoint, tmp_path, [r], steps=1, away_after=1) as host:
            wait_until(lambda: len(robots.heard(r)[0]) == 1, 10, "step 1 presented")
            for actuator in ("motion", "voice"):
                robots.put(keys.done(r, actuator), ActuatorDone(robot=r, step=1, service=actuator))
            empty = robots.readings(r, 1, (0.0, None, Emotion.NO_FACE))
            for sensor in ("talk", "distance", "emotion"):
                wait_until(lambda s=sensor: any(q.sensor == s for q in robots.heard(r)[1]), 10, f"the {sensor} request")
                robots.put(keys.reading(r, sensor), empty[sensor])
            wait_until(
                lambda: (
                    f"robot {r}: waiting before step 1: nobody is there (no face, nothing in range and no talk"
                    " for 1 steps; step 1 is not learned)" in caplog.text
                ),
                10,
                "the session to wait",
            )
            assert host.sessions[r].cycle.phase is Phase.AWAY
            probes = wait_until(lambda: [q for q in robots.heard(r)[1] if q.step == 0] or None, 10, "the probes")
            assert {q.sensor for q in probes} <= {"distance", "emotion"} and len(robots.heard(r)[0]) == 1
            robots.put(keys.reading(r, "emotion"), EmotionReading(robot=r, step=0, emotion=Emotion.NEUTRAL))
            wait_until(lambda: len(robots.heard(r)[0]) == 2, 10, "step 1 presented again")
            assert f"robot {r}: someone is there again (a face (neutral)) after" in caplog.text
            again = robots.answer_step(r, 1, (7.0, 50.0, Emotion.NEUTRAL))  # +1 0 +1 = 2: S' 2, r +5
            assert (again.step, again.score, again.reward) == (1, 2.0, 5.0)
            undone, taken = robots.heard(r)[0]
            assert (undone.category, undone.action.id) == (taken.category, taken.action.id)
            wait_until(host.finished, 10, "the session to end after its step")
    assert [(x.step, x.reward) for x in logged_steps(tmp_path / r)] == [(1, 5.0)]
