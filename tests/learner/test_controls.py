"""The operator's controls on the bus, sent by ``manami inject``, obeyed by a real learner process
among the simulated services: pause, resume, a marker, stop."""

from __future__ import annotations

import re

import pytest

from protocol.messages import StepRecord
from services.learner.persistence import load_learner
from services.testing import TestRobot, paused_before, wait_until

pytestmark = pytest.mark.slow

SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")


def control_script(command: str, note: str = "") -> str:
    return (
        f'hold = 0\n[[message]]\nkey = "control/command"\ntype = "control"\ncommand = "{command}"\n'
        f'source = "inject"\nnote = "{note}"\n'
    )


@pytest.mark.process
def test_pause_resume_marker_and_stop_from_inject(robot: TestRobot) -> None:
    for name in SERVICES:
        robot.start(name)
    learner = robot.start("learner", learner__step_interval=0.05)
    wait_until(lambda: len(robot.steps()) >= 3, 30, "3 steps")

    robot.inject(control_script("pause"))
    heard = wait_until(
        lambda: re.search(r"control: pause from inject (during|before) step \d+", learner.log_text()),
        10,
        "the learner to hear the pause",
    )
    paused = wait_until(lambda: re.search(r"paused before step (\d+)", learner.log_text()), 10, "the pause")
    # the step under way when the pause came completes; none begins after it
    assert int(paused.group(1)) == paused_before(heard[0])
    during = int(paused.group(1)) - 1  # the last step logged
    robot.inject(control_script("marker", "she looked away"))
    wait_until(lambda: "control: marker 'she looked away'" in learner.log_text(), 10, "the marker to be heard")
    robot.inject(control_script("marker", "child's name: Aiko T., age 4"))
    wait_until(lambda: "personal data (a name, an age)" in learner.log_text(), 10, "the warning of the second marker")
    assert "'she looked away' looks like" not in learner.log_text()  # the first marker holds none
    assert [r.step for r in robot.steps()] == list(range(1, during + 1))  # still paused: no new step

    robot.inject(control_script("resume"))
    wait_until(lambda: len(robot.steps()) >= during + 3, 30, "steps after resume")
    records = robot.steps()
    # step during+1, the first after; a marker that warned is kept as it was typed
    assert [m.note for m in records[during].markers] == ["she looked away", "child's name: Aiko T., age 4"]
    assert all(not r.markers for i, r in enumerate(records) if i != during)

    robot.inject(control_script("stop"))
    wait_until(lambda: not learner.running(), 30, "the learner to stop")
    assert learner.popen.returncode == 0, learner.log_text()
    final = robot.steps()
    assert f"stopped by the operator after step {final[-1].step}; everything is saved" in learner.log_text()
    assert [r.step for r in final] == list(range(1, len(final) + 1))
    state = load_learner(robot.data / "learner-frac.json")
    assert state.step == final[-1].step and state.state == final[-1].next_state


def test_a_marker_is_kept_in_the_json_log_line() -> None:
    from protocol.codec import decode_json, encode_json
    from protocol.messages import Marker

    record = StepRecord(
        robot="r",
        algorithm="frac",
        step=1,
        state=1,
        category=0,
        action="a",
        talk_seconds=None,
        distance_cm=None,
        emotion=None,
        score=0.0,
        next_state=1,
        reward=-5.0,
        forgot=False,
        degraded=True,
        time=1.0,
        markers=(Marker(time=2.5, note="x", source="console"),),
    )
    line = encode_json(record)
    assert b'"markers":[{"time":2.5,"note":"x","source":"console"}]' in line
    assert decode_json(line, StepRecord) == record
    # a log written before markers existed still reads
    old = line.replace(b',"markers":[{"time":2.5,"note":"x","source":"console"}]', b"")
    assert decode_json(old, StepRecord).markers == ()
