"""The learner host: one process, a session per robot; one robot's fault never holds up another's step.

Real processes on loopback: a router; robot A's simulated services as fleet processes (one process
each, serving A); robot B's as single-robot processes, so one of them can be killed, restarted in a
loop or fed bad input; ``manami run learner --robots A,B`` the host. Isolation is shown by counting:
while B waits out its dead sensor's deadline (2.3 s a step), A completes many steps.
"""

from __future__ import annotations

import json
import signal
import textwrap
import time
from pathlib import Path

import pytest

from protocol import keys
from protocol.bus import BusSettings, Counters, fetch, open_session
from protocol.messages import LearnerTables, StepRecord
from services.testing import TestRobot, logged_steps as steps, wait_until
from tests.bus.test_processes import assert_whole_log

pytestmark = [pytest.mark.slow, pytest.mark.process]

SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")
HOST_SETTINGS = {"learner__quiet": True, "learner__wait_for": [*SERVICES]}


def between(records: list[StepRecord], start: float, end: float) -> int:
    return sum(start < r.time < end for r in records)


def status_rows(robot: TestRobot) -> dict[str, dict]:
    rows = (json.loads(line) for line in robot.manami("status", "--all", "--json", check=False).stdout.splitlines())
    return {row["robot"]: row for row in rows}


@pytest.fixture
def fleet(robot: TestRobot) -> tuple[TestRobot, str, str]:
    a, b = f"{robot.id}a", f"{robot.id}b"
    for service in SERVICES:
        process = robot.start(service, wait=False, log_name=f"{service}-a", robots=[a])
        wait_until(lambda p=process, s=service: f"{s} up for robot {a}" in p.log_text(), 20, f"{service} of A")
    return robot, a, b


def start_b(robot: TestRobot, b: str, service: str, log_name: str | None = None):  # noqa: ANN201
    process = robot.start(service, wait=False, log_name=log_name or f"{service}-b", robot=b)
    wait_until(lambda: f"{service} up for robot {b}" in process.log_text(), 20, f"{service} of B")
    return process


def test_a_dead_sensor_bad_input_and_a_crash_loop_of_one_robot_never_hold_up_the_other(fleet, tmp_path: Path):
    robot, a, b = fleet
    b_services = {service: start_b(robot, b, service) for service in SERVICES}
    data = tmp_path / "host"
    host = robot.start("learner", wait=False, robots=[a, b], learner__data=str(data), **HOST_SETTINGS)
    wait_until(lambda: len(steps(data / a)) >= 5 and len(steps(data / b)) >= 5, 60, "both robots learning")

    # B's vision hangs (SIGSTOP: alive, answering nothing): B's step waits out the emotion deadline
    b_services["vision"].popen.send_signal(signal.SIGSTOP)
    try:
        wait_until(lambda: any(r.degraded for r in steps(data / b)), 30, "a step of B without vision")
    finally:
        b_services["vision"].popen.send_signal(signal.SIGCONT)
    b_steps = steps(data / b)
    late = next(i for i, r in enumerate(b_steps) if r.degraded)
    started, ended = b_steps[late - 1].time, b_steps[late].time
    assert b_steps[late].degraded_sensors == ("vision",)
    assert ended - started > 2.0  # B's step waited for its deadline (emotion 2 s + 0.3 s grace)...
    assert between(steps(data / a), started, ended) >= 20  # ...while A went on with its own steps
    assert not any(r.degraded for r in steps(data / a))

    # bad input on B's keys: dropped and counted, nothing of it reaches a step, A goes on
    before = len(steps(data / a))
    script = robot.folder / "bad.toml"
    script.write_text(
        textwrap.dedent(f"""\
        hold = 0.0
        [[message]]
        key = "manami/{b}/audio/talk"
        raw = "not a message"
        [[message]]
        key = "manami/{b}/range/distance"
        raw_hex = "c1"
        """)
    )
    robot.manami("inject", str(script))
    wait_until(lambda: len(steps(data / a)) >= before + 20, 30, "20 more steps of A after B's bad input")
    rows = wait_until(
        lambda: (r := status_rows(robot)).get(b, {}).get("dropped", 0) >= 2 and r,
        20,
        "B's dropped payloads in its status",
    )
    assert rows[a]["dropped"] == 0 and rows[a]["degraded"] == 0 and rows[a]["step"] > rows[b]["step"]

    # B's audio in a crash loop: killed and started again, three times; A's steps never stop
    for round_ in range(3):
        before = len(steps(data / a))
        b_services["audio"].kill()
        wait_until(lambda n=before: len(steps(data / a)) >= n + 10, 30, "A's steps while B's audio is down")
        b_services["audio"] = start_b(robot, b, "audio", log_name=f"audio-b-{round_}")
    wait_until(lambda: status_rows(robot).get(b, {}).get("restarts", 0) >= 3, 20, "B's three restarts counted")
    assert status_rows(robot)[a]["restarts"] == 0

    host.stop(timeout=10)
    for name in (a, b):
        assert_whole_log(steps(data / name), len(steps(data / name)))


def test_sessions_come_and_go_with_their_robots_while_the_host_runs(fleet, tmp_path: Path):
    robot, a, b = fleet
    data = tmp_path / "host"
    host = robot.start(
        "learner",
        wait=False,
        robots=[a],
        learner__data=str(data),
        learner__discover=True,
        learner__forget_after=1.0,
        learner__startup_timeout=5.0,
        **HOST_SETTINGS,
    )
    wait_until(lambda: len(steps(data / a)) >= 3, 60, "A learning")
    assert not (data / b).exists()
    b_services = [start_b(robot, b, service) for service in SERVICES]  # B appears: the host takes it on
    wait_until(lambda: len(steps(data / b)) >= 3, 60, "a session for B, learning")
    for process in b_services:  # B goes away: its session ends a second later, its folder kept
        process.stop(timeout=5)
    wait_until(lambda: f"robot {b}: session ended" in host.log_text(), 30, "B's session to end")
    kept = steps(data / b)
    assert_whole_log(kept, len(kept))
    rows = status_rows(robot)
    assert b not in rows and rows[a]["alive"] == sorted([*SERVICES, "learner"])
    before = len(steps(data / a))
    wait_until(lambda: len(steps(data / a)) >= before + 5, 30, "A going on after B left")
    # A's tables as the host answers a get (a console opened late): those of its last step or the one before
    # (told after its commit); B, no longer served, has no answer
    session = open_session(BusSettings(mode="client", connect=(robot.endpoint,)))
    try:
        logged = len(steps(data / a))
        shown = fetch(session, keys.tables(a), LearnerTables, "", 5.0, Counters())
        assert shown is not None and shown.robot == a and logged - 1 <= shown.step <= len(steps(data / a))
        assert fetch(session, keys.tables(b), LearnerTables, "", 1.0, Counters()) is None
    finally:
        session.close()
    host.stop(timeout=10)


def control(robot: TestRobot, target: str, command: str) -> None:
    script = robot.folder / f"control-{command}.toml"
    script.write_text(
        f'hold = 0.0\n[[message]]\nkey = "manami/{target}/control/command"\ntype = "control"\nrobot = "{target}"\n'
        f'command = "{command}"\nsource = "test"\n'
    )
    robot.manami("inject", str(script))


def test_an_operator_pauses_resumes_and_stops_one_session_of_the_host(fleet, tmp_path: Path):
    robot, a, _ = fleet
    data = tmp_path / "host"
    host = robot.start(
        "learner", wait=False, robots=[a], learner__data=str(data), learner__step_interval=0.05, **HOST_SETTINGS
    )
    wait_until(lambda: len(steps(data / a)) >= 3, 60, "A learning")
    control(robot, a, "pause")
    wait_until(lambda: f"robot {a}: control: pause from test" in host.log_text(), 20, "the pause heard")
    # the step under way, if any, completes: at most one more (a log read mid-line is empty: read again)
    paused_at = len(wait_until(lambda: steps(data / a), 20, "A's log"))
    time.sleep(0.5)  # ten step intervals
    assert len(steps(data / a)) <= paused_at + 1
    control(robot, a, "resume")
    wait_until(lambda: f"robot {a}: control: resume from test" in host.log_text(), 20, "the resume heard")
    wait_until(lambda: len(steps(data / a)) >= paused_at + 5, 30, "steps again after the resume")
    control(robot, a, "stop")
    wait_until(lambda: f"robot {a}: control: stop from test" in host.log_text(), 20, "the stop heard")
    stopped_at = len(steps(data / a))
    row = status_rows(robot)[a]  # the host answers after the stop: at most the step under way completed
    assert row["step"] <= stopped_at + 1 and len(steps(data / a)) <= stopped_at + 1
    assert_whole_log(steps(data / a), len(steps(data / a)))
    host.stop(timeout=10)
