"""Many robots from one process per service: the simulated sensors, actuators and participant serve
two robots each, beside one learner per robot, on one router; ``manami status --all`` lists both
(a table, or with ``--json`` a JSON line each)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from services.testing import TestRobot, logged_steps as steps, wait_until
from tests.bus.test_processes import assert_whole_log

pytestmark = pytest.mark.slow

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
