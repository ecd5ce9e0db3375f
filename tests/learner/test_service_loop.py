"""The learner's main loop on an in-memory node (``FakeNode``): no router. The test plays the robot:
it answers each published action and sense request, and takes the robot away and back between steps."""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

import pytest

from protocol import keys
from protocol.messages import (
    ActuatorDone,
    ControlCommand,
    DistanceReading,
    Emotion,
    EmotionReading,
    StepRecord,
    TalkReading,
)
from protocol.sensors import SENSORS
from protocol.steplog import read_steps
from services.config import load_config
from services.common.fake_node import FakeNode
from services.learner.persistence import load_learner
from services.learner.service import main
from services.testing import wait_until

R = "r1"
ROBOT = ("audio", "range", "vision", "motion", "voice")


class Learner:
    def __init__(self, tmp_path: Path, node: FakeNode, steps: int, **learner: Any) -> None:
        self.node = node
        self.config = load_config(
            environ={},
            overrides={
                "robot": R,
                "learner.steps": steps,
                "learner.data": str(tmp_path),
                "learner.durable": False,
                "learner.quiet": True,
                "learner.startup_timeout": 0.1,
                **{f"learner.{name}": value for name, value in learner.items()},
            },
        )
        self.stop = threading.Event()
        self.result: list[int] = []
        self.thread = threading.Thread(
            daemon=True, target=lambda: self.result.append(main(self.config, self.stop, lambda n, c: node))
        )

    def answer_step(
        self,
        step: int,
        talk: float | None,
        cm: float | None,
        emotion: Emotion | None,
        nth: dict[str, int] | None = None,
        record: bool = True,
    ) -> StepRecord | None:
        """Wait for step ``step``'s action, report it done, answer each sense request; its record
        (``record`` false: none is waited for). ``nth``: which action or request (by key: "action"
        or the sensor) it is, when not the ``step``-th (a step taken again, presence probes)."""
        node, nth = self.node, nth or {}
        count = nth.get("action", step)
        action = node.wait_published(keys.action(R), count=count)[count - 1]
        assert action.step == step
        for actuator in ("motion", "voice"):
            node.deliver(keys.done(R, actuator), ActuatorDone(robot=R, step=step, service=actuator))
        readings = {
            "talk": TalkReading(robot=R, step=step, seconds=talk),
            "distance": DistanceReading(robot=R, step=step, cm=cm),
            "emotion": EmotionReading(robot=R, step=step, emotion=emotion),
        }
        for sensor in SENSORS.names:
            count = nth.get(sensor, step)
            request = node.wait_published(keys.sense(R, sensor), count=count)[count - 1]
            assert request.step == step
            assert node.deliver(keys.reading(R, sensor), readings[sensor]) == 1
        if not record:
            return None
        settled: StepRecord = node.wait_published(keys.step(R), count=step)[step - 1]
        return settled


def run(tmp_path: Path, alive: tuple[str, ...], steps: int, **settings: Any) -> Learner:
    learner = Learner(tmp_path, FakeNode("learner", robot=R, alive=alive), steps=steps, **settings)
    learner.thread.start()
    return learner


def finish(learner: Learner) -> None:
    learner.thread.join(20)
    assert not learner.thread.is_alive() and learner.result == [0] and learner.node.closed


def test_the_learner_steps_on_a_fake_node(tmp_path: Path) -> None:
    learner = run(tmp_path, ROBOT, steps=2)
    try:
        first = learner.answer_step(1, talk=9.5, cm=18.0, emotion=Emotion.HAPPY)  # +2 +2 +2: S' 3, r +10
        assert (first.score, first.next_state, first.reward, first.degraded) == (6.0, 3, 10.0, False)
        second = learner.answer_step(2, talk=3.0, cm=150.0, emotion=Emotion.SAD)  # 0 -2 -2: S' 0, r -10
        assert (second.step, second.state, second.score, second.next_state, second.reward) == (2, 3, -4.0, 0, -10.0)
        wait_until(lambda: learner.node.steps.get(R) == 2, 10, "the status to say step 2")
        answered = learner.node.query(keys.tables(R))  # while it serves its robot
    finally:
        learner.stop.set()
        finish(learner)
    assert [r.step for r in read_steps(tmp_path / "steps-frac.jsonl")] == [1, 2]
    # its tables after each step, and the latest as the answer to a get (a console opened late); by hand:
    # Q(S, c) += 0.9 (r + 0.5 max Q(S', .) - Q(S, c)), R(c, tau) = 15 (3 - tau) / 3
    after_first, after_second = learner.node.published(keys.tables(R))
    assert (after_first.step, after_first.state, after_second.step, after_second.state) == (1, 3, 2, 0)
    assert after_first.q[first.state][first.category] == 9.0 and after_first.r[first.category] == 15.0
    old, best_next = after_first.q[3][second.category], max(after_first.q[0])
    assert after_second.q[3][second.category] == pytest.approx(old + 0.9 * (-10.0 + 0.5 * best_next - old))
    assert after_second.r[second.category] == 15.0
    if first.category != second.category:
        assert after_second.r[first.category] == 10.0
    assert answered == after_second


def test_the_learner_waits_while_every_sensor_is_away(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="services.learner.host")
    learner = run(tmp_path, ("motion", "voice"), steps=1)
    try:
        wait_until(
            lambda: "waiting before step 1: no sensor is alive (audio, range, vision)" in caplog.text,
            20,
            "the learner to wait for the robot",
        )
        assert learner.node.published(keys.action(R)) == []  # nothing is presented while it waits
        for sensor in ("audio", "range", "vision"):
            learner.node.set_alive(sensor, True)
        record = learner.answer_step(1, talk=7.0, cm=50.0, emotion=Emotion.NEUTRAL)  # +1 0 +1: S' 2, r +5
        assert (record.score, record.next_state, record.reward) == (2.0, 2, 5.0)
        assert "the robot is back" in caplog.text
    finally:
        learner.stop.set()
        finish(learner)


@pytest.mark.parametrize("ending", ["no readings", "services gone"])
def test_a_step_under_way_when_the_learner_is_stopped_is_neither_logged_nor_learned(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, ending: str
) -> None:
    """Stopped during step 2, then what a stopping robot sends: its sensors answer "no reading" (the
    participant they hear ended first), or their tokens go. Neither reaches the learner as step 2."""
    caplog.set_level(logging.INFO, logger="services.learner.host")
    learner = run(tmp_path, (*ROBOT, "participant"), steps=0)
    node = learner.node
    try:
        learner.answer_step(1, talk=9.5, cm=18.0, emotion=Emotion.HAPPY)
        (action,) = node.wait_published(keys.action(R), count=2)[1:]
        assert action.step == 2
        learner.stop.set()
        node.set_alive("participant", False)
        for actuator in ("motion", "voice"):
            node.deliver(keys.done(R, actuator), ActuatorDone(robot=R, step=2, service=actuator))
        if ending == "no readings":
            for sensor, reading in (
                ("talk", TalkReading(robot=R, step=2, seconds=None)),
                ("distance", DistanceReading(robot=R, step=2, cm=None)),
                ("emotion", EmotionReading(robot=R, step=2, emotion=None)),
            ):
                node.deliver(keys.reading(R, sensor), reading)
        else:
            for service in ROBOT:
                node.set_alive(service, False)
    finally:
        learner.stop.set()
        finish(learner)
    assert [r.step for r in node.published(keys.step(R))] == [1]
    assert [r.step for r in read_steps(tmp_path / "steps-frac.jsonl")] == [1]
    assert "stopped during step 2: it is not learned nor logged" in caplog.text
    assert load_learner(tmp_path / "learner-frac.json").step == 1


def test_nobody_there_pauses_the_learner_until_a_probe_sees_someone_and_that_step_is_not_learned(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """learner.away_after = 2: two steps of an empty room (no face, 400 cm: nothing in range, no talk);
    the second is not learned, the learner asks range and vision for step 0 until one sees someone."""
    caplog.set_level(logging.INFO, logger="services.learner.host")
    learner = run(tmp_path, ROBOT, steps=2, away_after=2)
    node = learner.node
    try:
        first = learner.answer_step(1, talk=0.0, cm=400.0, emotion=Emotion.NO_FACE)  # 0 -2 0: S' 0, r -10
        assert first is not None and (first.score, first.reward) == (-2.0, -10.0)
        learner.answer_step(2, talk=0.0, cm=400.0, emotion=Emotion.NO_FACE, record=False)
        wait_until(
            lambda: (
                "waiting before step 2: nobody is there (no face, nothing in range and no talk for 2 steps;"
                " step 2 is not learned)" in caplog.text
            ),
            10,
            "the learner to pause",
        )
        probe = node.wait_published(keys.sense(R, "distance"), count=3)[2]  # steps 1 and 2, then the probe
        assert (probe.step, node.wait_published(keys.sense(R, "emotion"), count=3)[2].step) == (0, 0)
        assert len(node.published(keys.action(R))) == 2  # no action while nobody is there
        node.deliver(keys.reading(R, "emotion"), EmotionReading(robot=R, step=0, emotion=Emotion.NO_FACE))
        node.deliver(keys.reading(R, "distance"), DistanceReading(robot=R, step=0, cm=30.0))
        wait_until(lambda: "someone is there again (something in range (30 cm))" in caplog.text, 10, "the return")
        # step 2 again (the 3rd action; the 3rd talk request, the 4th distance and emotion ones)
        again = learner.answer_step(
            2, talk=9.5, cm=30.0, emotion=Emotion.HAPPY, nth={"action": 3, "talk": 3, "distance": 4, "emotion": 4}
        )
        assert again is not None and (again.score, again.reward) == (5.0, 10.0)  # +2 +1 +2: S' 3
    finally:
        learner.stop.set()
        finish(learner)
    assert [(r.step, r.reward) for r in read_steps(tmp_path / "steps-frac.jsonl")] == [(1, -10.0), (2, 10.0)]
    assert load_learner(tmp_path / "learner-frac.json").step == 2


def test_a_control_says_during_the_step_under_way_and_before_the_next_one_between_steps(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A pause while step 2 is under way (its action out, its readings not in) is heard "during step 2",
    and step 2 completes; between steps (paused after step 2; the robot away before step 4) no step is
    under way, and what is heard then is "before" the step it holds back (``services.testing.paused_before``)."""
    caplog.set_level(logging.INFO, logger="services.learner.host")
    learner = run(tmp_path, ROBOT, steps=0)
    node = learner.node

    def control(command: str, note: str = "") -> None:
        node.deliver(keys.control(R), ControlCommand(robot=R, command=command, source="test", note=note))

    def logged(line: str) -> None:
        wait_until(lambda: f"robot {R}: {line}" in caplog.messages, 10, repr(line))

    try:
        learner.answer_step(1, talk=9.5, cm=18.0, emotion=Emotion.HAPPY)
        node.wait_published(keys.action(R), count=2)
        control("pause")
        logged("control: pause from test during step 2")
        learner.answer_step(2, talk=3.0, cm=150.0, emotion=Emotion.SAD)
        logged("paused before step 3; waiting for resume (or stop)")
        control("marker", "she looked away")
        logged("control: marker 'she looked away' from test before step 3")
        control("resume")
        logged("control: resume from test before step 3")
        logged("resumed; going on with step 3")
        third = learner.answer_step(3, talk=7.0, cm=50.0, emotion=Emotion.NEUTRAL)
        assert [m.note for m in third.markers] == ["she looked away"]
        # step 4 began as step 3 settled (on this thread): the sensors gone, it is dropped, to be taken again
        assert node.published(keys.action(R))[-1].step == 4
        for sensor in ("audio", "range", "vision"):
            node.set_alive(sensor, False)
        logged("the robot went away during step 4; it will be taken again")
        logged("waiting before step 4: no sensor is alive (audio, range, vision)")
        control("pause")
        logged("control: pause from test before step 4")
        logged("paused before step 4; waiting for resume (or stop)")
        assert len(node.published(keys.action(R))) == 4  # nothing presented since
    finally:
        learner.stop.set()
        finish(learner)
    assert [r.step for r in read_steps(tmp_path / "steps-frac.jsonl")] == [1, 2, 3]
    controls = [
        line.removeprefix(f"robot {R}: ") for line in caplog.messages if line.startswith(f"robot {R}: control: ")
    ]
    assert controls == [
        "control: pause from test during step 2",
        "control: marker 'she looked away' from test before step 3",
        "control: resume from test before step 3",
        "control: pause from test before step 4",
    ]


def test_the_learner_hears_only_its_robots_keys_obeys_its_operator_and_ends_at_a_stop(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A pause during step 2 lets it complete and holds back step 3; a marker heard while paused lands
    in step 3's record; an operator's stop during step 4 lets it complete and ends the learner (0)."""
    caplog.set_level(logging.INFO, logger="services.learner.host")
    learner = run(tmp_path, ROBOT, steps=0)
    node = learner.node

    def control(command: str, note: str = "") -> None:
        assert node.deliver(keys.control(R), ControlCommand(robot=R, command=command, note=note, source="test")) == 1

    try:
        learner.answer_step(1, talk=9.5, cm=18.0, emotion=Emotion.HAPPY)
        assert all(keys.robot_of_key(key) == R for key in node.listened())  # no other robot's key, no wildcard
        assert len(node.listened()) == 8  # 3 readings, 2 done, the controls, its tables, the tokens
        node.wait_published(keys.action(R), count=2)
        control("pause")
        learner.answer_step(2, talk=3.0, cm=150.0, emotion=Emotion.SAD)
        wait_until(lambda: "paused before step 3; waiting for resume (or stop)" in caplog.text, 10, "the pause")
        assert "control: pause from test during step 2" in caplog.text
        control("marker", "she looked away")
        assert "control: marker 'she looked away' from test before step 3" in caplog.text
        assert len(node.published(keys.action(R))) == 2  # none while paused
        control("resume")
        assert "resumed; going on with step 3" in caplog.text
        third = learner.answer_step(3, talk=7.0, cm=50.0, emotion=Emotion.NEUTRAL)
        assert third is not None and [m.note for m in third.markers] == ["she looked away"]
        assert node.details(R) == {"algorithm": "frac", "degraded": 0, "restarts": 0, "stale": 0}
        node.wait_published(keys.action(R), count=4)
        control("stop")
        learner.answer_step(4, talk=7.0, cm=50.0, emotion=Emotion.NEUTRAL)
        learner.thread.join(20)  # it ends by itself: nobody sets its stop event
        assert learner.result == [0] and not learner.stop.is_set()
    finally:
        learner.stop.set()
        finish(learner)
    assert "stopped by the operator after step 4; everything is saved" in caplog.text
    assert [r.step for r in read_steps(tmp_path / "steps-frac.jsonl")] == [1, 2, 3, 4]


class AskingAtItsToken(FakeNode):
    """A console that asks for the learner's tables the moment its token comes (web's ``ask_tables``)."""

    def add(self, robot: str) -> None:
        super().add(robot)
        self.asked_at_token = self.query(keys.tables(robot))


def test_the_tables_are_answered_from_the_learners_token_on(tmp_path: Path) -> None:
    """The token comes before the session is seen (its first step may begin at once); a console that asks
    then, and asks once, must have the tables: with none it showed an empty table until a step."""
    node = AskingAtItsToken("learner", robot=R, alive=ROBOT)
    learner = Learner(tmp_path, node, steps=1)
    learner.thread.start()
    try:
        assert node.announced.wait(10)
        learner.answer_step(1, talk=9.5, cm=18.0, emotion=Emotion.HAPPY)
    finally:
        learner.stop.set()
        finish(learner)
    assert node.asked_at_token is not None
    assert (node.asked_at_token.robot, node.asked_at_token.algorithm, node.asked_at_token.step) == (R, "frac", 0)
