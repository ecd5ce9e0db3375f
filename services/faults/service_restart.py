"""SIGKILL each service around the learner, and the Zenoh router, then start it again.

The learner runs as a client of the router (as on a PC), the robot's services as peers beside it
(as on the robot). While a sensor is away steps go on degraded; while an actuator is away its part
of the action is recorded as not done; while the router is away the learner hears no one, so it
waits. Recovery: from the restarted process being up (announced, or the router listening) until a
step settles with it taking part again.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from protocol import keys
from protocol.messages import StepRecord
from services.faults.report import FaultReport
from services.faults.session import PROBLEM, ROBOT_SERVICES, check_session, problem_notes, start_robot
from services.testing import TestRobot, wait_until

TARGETS = (*ROBOT_SERVICES, "router")
LEARNER: dict[str, Any] = {
    "bus__mode": "client",
    "learner__step_interval": 0.05,
    "learner__deadlines__talk": 1.0,
    "learner__deadlines__distance": 1.0,
    "learner__deadlines__emotion": 1.0,
    "learner__deadlines__actuators": 1.0,
}


def took_part(record: StepRecord, target: str) -> bool:
    if target in keys.SENSOR_SERVICES:
        return target not in record.degraded_sensors
    if target in keys.ACTUATOR_SERVICES:
        return target not in record.missing_actuators
    return not record.degraded and not record.missing_actuators  # participant, router: a whole step


def run(work_dir: Path, quick: bool) -> FaultReport:
    downtimes = (1.0,) if quick else (0.5, 1.5, 3.0)
    folder = work_dir / "service-restart"
    folder.mkdir(parents=True, exist_ok=True)
    robot = TestRobot(folder)
    recoveries: list[float] = []
    notes: list[str] = []
    faults = 0
    try:
        start_robot(robot, paced=False)
        processes = {p.name: p for p in robot.processes}
        learner = robot.start("learner", **LEARNER)
        wait_until(lambda: len(robot.steps()) >= 5, 30, "5 steps before the first fault")
        while_away: dict[str, list[StepRecord]] = {}
        back_in: dict[str, list[float]] = {}
        for round_, downtime in enumerate(downtimes):
            for target in TARGETS:
                # the step under way at the kill may have heard the target already: count from the next
                under_way = max((r.step for r in robot.steps()), default=0) + 1
                processes[target].kill()
                faults += 1
                time.sleep(downtime)
                if not learner.running():
                    raise RuntimeError(f"the learner stopped while {target} was away:\n{learner.log_text()}")
                # away: the steps settled before the restart began (one settled while it starts may use it)
                restarting_wall = time.time()
                processes[target] = robot.start(target, log_name=f"{target}-{round_ + 1}")
                back, back_wall = time.monotonic(), time.time()
                while_away.setdefault(target, []).extend(
                    r for r in robot.steps() if under_way < r.step and r.time < restarting_wall
                )

                def used_again(back_wall: float = back_wall, target: str = target) -> StepRecord | None:
                    return next((r for r in robot.steps() if r.time > back_wall and took_part(r, target)), None)

                wait_until(used_again, 30, f"a step with {target} again")
                recoveries.append(round(time.monotonic() - back, 3))
                back_in.setdefault(target, []).append(recoveries[-1])
        stopped = [name for name, p in [*processes.items(), ("learner", learner)] if not p.running()]
        if stopped:
            notes.append(f"{PROBLEM}stopped by themselves: {', '.join(stopped)}")
        learner.stop()
        for target, records in while_away.items():
            if target in keys.SENSOR_SERVICES:
                shown = sum(target in r.degraded_sensors for r in records)
                what = "degraded"
            elif target in keys.ACTUATOR_SERVICES:
                shown = sum(target in r.missing_actuators for r in records)
                what = f"without {target}"
            else:
                shown, what = len(records), "settled"
            notes.append(
                f"{target}: {len(records)} steps while away ({shown} {what}), back in "
                f"{'/'.join(f'{t:.2f}' for t in back_in[target])} s"
            )
    finally:
        robot.stop_all()
    check = check_session(robot.data)
    notes += problem_notes(check, robot.logs)
    return FaultReport(
        name="service-restart",
        faults_injected=faults,
        steps_completed=check.steps,
        steps_lost=check.lost,
        steps_duplicated=check.duplicated,
        recovery_seconds=recoveries,
        notes="; ".join(notes),
    )
