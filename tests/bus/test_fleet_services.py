"""Many robots from one process per service: the simulated sensors, actuators and participant serve
two robots each, beside one learner per robot, on one router; ``manami status --all`` lists both
(a table, or with ``--json`` a JSON line each). The paced person of each robot answers after its own
talk; an actuator whose action takes simulated time performs one robot's after another's."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.catalogue import Action, load_catalogue
from services.participant.__main__ import person_seed
from services.participant.person import SimulatedPerson
from services.testing import TestRobot, logged_steps as steps, wait_until
from tests.bus.test_processes import assert_whole_log

pytestmark = [pytest.mark.slow, pytest.mark.process]

FLEET_SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")
STEPS = 6


def test_one_process_per_service_serves_two_robots_each_learning_its_own_person(robot: TestRobot, tmp_path: Path):
    names = [f"{robot.id}a", f"{robot.id}b"]
    for service in FLEET_SERVICES:
        process = robot.start(service, wait=False, robots=names)
        wait_until(
            lambda p=process, s=service: all(f"{s} up for robot {name}" in p.log_text() for name in names),
            20,
            f"{service} to serve both robots",
        )
    data = {name: tmp_path / name for name in names}
    for name in names:
        robot.start(
            "learner",
            wait=False,
            log_name=f"learner-{name}",
            robot=name,
            learner__data=str(data[name]),
            learner__step_interval=0.05,
            learner__quiet=True,
            learner__wait_for=[*FLEET_SERVICES],
        )
    wait_until(lambda: all(len(steps(folder)) >= STEPS for folder in data.values()), 60, f"{STEPS} steps each")
    rows = [json.loads(line) for line in robot.manami("status", "--all", "--json").stdout.splitlines()]
    mine = {row["robot"]: row for row in rows if row["robot"] in names}
    assert sorted(mine) == names
    for row in mine.values():
        assert row["alive"] == sorted([*FLEET_SERVICES, "learner"])
        assert row["step"] >= STEPS and row["algorithm"] == "frac"
        assert row["degraded"] == row["restarts"] == row["dropped"] == 0
    # the same as a table, a row a robot
    drawn = robot.manami("status", "--all").stdout
    assert "2 robots on the network" in drawn
    table = [
        [cell.strip() for cell in re.split("[│┃]", line)[1:-1]] for line in drawn.splitlines() if re.match("[│┃]", line)
    ]
    assert table[0] == ["robot", "step", "algorithm", "degraded", "restarts", "dropped", "missing"]
    assert [cells[0] for cells in table[1:]] == names
    for cells in table[1:]:  # every service and the learner alive: none missing
        assert int(cells[1]) >= STEPS and cells[2:] == ["frac", "0", "0", "0", "-"]
    logs = {name: steps(folder)[:STEPS] for name, folder in data.items()}
    for name, records in logs.items():
        assert_whole_log(records, STEPS)
        assert {r.robot for r in records} == {name}
        assert not any(r.degraded or r.missing_actuators for r in records)
    # each robot's person is its own (seeds 1 and 2): their answers differ
    answers = {name: [(r.talk_seconds, r.distance_cm, r.emotion) for r in records] for name, records in logs.items()}
    assert answers[names[0]] != answers[names[1]]


def inject_actions(robot: TestRobot, names: list[str], action: Action) -> None:
    """The same action command, step 1, to each of ``names`` in one instant."""
    messages = "".join(
        f'[[message]]\nkey = "manami/{name}/learner/action"\ntype = "action"\nrobot = "{name}"\nstep = 1\n'
        f'category = 4\naction = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}",'
        f' motion = "{action.motion}" }}\n'
        for name in names
    )
    robot.inject("hold = 0.0\n" + messages)


#: how much earlier a service may hear a command than the test's own session does (seen: 0.8 ms)
HEARD_APART = 0.05


class Arrivals:
    """When each robot's action command, and each robot's answer on ``answer`` (a key under the robot),
    reached the test's own session: the command's time is when it was put (inject's start is not)."""

    def __init__(self, robot: TestRobot, answer: str) -> None:
        self.session = open_session(BusSettings(connect=(robot.endpoint,)))
        self.lock = threading.Lock()
        self.times: dict[tuple[str, str], float] = {}
        self._subscribers = [
            self.session.declare_subscriber(f"manami/*/{key}", self._heard(kind))
            for kind, key in (("action", "learner/action"), ("answer", answer))
        ]

    def _heard(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def callback(sample: zenoh.Sample) -> None:
            with self.lock:
                self.times.setdefault((kind, keys.robot_of_key(str(sample.key_expr))), time.monotonic())

        return callback

    def took(self, names: list[str], timeout: float = 30) -> dict[str, float]:
        """Seconds from each robot's command to its answer, once every one has come."""

        def all_came() -> dict[str, float] | None:
            with self.lock:
                if not all(("answer", name) in self.times and ("action", name) in self.times for name in names):
                    return None
                return {name: self.times["answer", name] - self.times["action", name] for name in names}

        return wait_until(all_came, timeout, "every robot's command and answer")

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.session.close()


@pytest.fixture
def arrivals(robot: TestRobot) -> Iterator[Callable[[str], Arrivals]]:
    opened: list[Arrivals] = []

    def open_for(answer: str) -> Arrivals:
        opened.append(Arrivals(robot, answer))
        return opened[-1]

    try:
        yield open_for
    finally:
        for watcher in opened:
            watcher.close()


def test_a_paced_fleet_person_answers_each_robot_after_its_own_talk(robot: TestRobot, arrivals) -> None:
    """Each robot's person talks as long as its response says, from when the command arrived (where
    it arrives, on Zenoh's thread); one person's longer talk holds up no other robot's answer."""
    names = [f"{robot.id}a", f"{robot.id}b"]
    action = load_catalogue().action("joke_owl")
    # seed 4 gives the two robots' persons (seeds 4 and 5) 3 s and 9 s of talk for this action
    talks = [SimulatedPerson(load_catalogue(), seed=person_seed(4, i)).respond(action.id).talk_seconds for i in (0, 1)]
    assert talks == [3.0, 9.0]
    participant = robot.start("participant", wait=False, robots=names, participant__seed=4, participant__paced=True)
    wait_until(lambda: f"participant up for robot {names[1]}" in participant.log_text(), 20, "the participant")
    watcher = arrivals("participant/response")
    inject_actions(robot, names, action)
    took = watcher.took(names)
    # timed from when the test's session heard the command, which the participant may hear a little before
    assert [took[name] >= talk - HEARD_APART for name, talk in zip(names, talks)] == [True, True], took
    # the 3 s talk's answer is not held up by the 9 s one: it comes before that talk could be over
    assert took[names[0]] < talks[1], took


def test_a_fleet_actuator_whose_action_takes_time_performs_one_robot_after_another(robot: TestRobot, arrivals) -> None:
    """With simulated time for a motion (options.seconds_per_motion), fleet motion performs on its main
    thread (not Zenoh's, which it would hold up), one robot's after another's: each done comes after
    its motion's time, the second after both."""
    names = [f"{robot.id}a", f"{robot.id}b"]
    motion = robot.start("motion", wait=False, robots=names, motion__options__seconds_per_motion=0.5)
    wait_until(lambda: f"motion up for robot {names[1]}" in motion.log_text(), 20, "motion")
    watcher = arrivals("motion/done")
    inject_actions(robot, names, load_catalogue().action("joke_owl"))
    took = sorted(watcher.took(names).values())
    assert 0.5 - HEARD_APART <= took[0] and 1.0 - HEARD_APART <= took[1] < 10, took
