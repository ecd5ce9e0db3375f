"""Freeze a service (SIGSTOP) for longer than the link lease, then let it go on (SIGCONT).

A hung process still holds its sockets, so only its silence tells: its steps first miss their
deadlines, then the lease (3 s) runs out, its liveliness token goes and steps skip it at once.
Let go, it finds its links closed, dials again by itself and is used again; the requests that
waited in its queue past their timeout are skipped, not answered late.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from protocol.messages import StepRecord
from services.faults.report import FaultReport
from services.faults.service_restart import LEARNER, took_part
from services.faults.session import PROBLEM, check_session, problem_notes, start_robot
from services.testing import TestRobot, wait_until

TARGETS = ("vision", "motion")


def run(work_dir: Path, quick: bool) -> FaultReport:
    frozen_for = (5.0,) if quick else (5.0, 8.0)
    folder = work_dir / "service-hang"
    folder.mkdir(parents=True, exist_ok=True)
    robot = TestRobot(folder)
    recoveries: list[float] = []
    notes: list[str] = []
    faults = 0
    processes = {}
    try:
        start_robot(robot, paced=False)
        processes = {p.name: p for p in robot.processes}
        learner = robot.start("learner", **LEARNER)
        wait_until(lambda: len(robot.steps()) >= 5, 30, "5 steps before the first fault")
        for seconds in frozen_for:
            for target in TARGETS:
                processes[target].signal(signal.SIGSTOP)
                faults += 1
                frozen_at = time.time()
                time.sleep(seconds)
                processes[target].signal(signal.SIGCONT)
                resumed, resumed_wall = time.monotonic(), time.time()

                def used_again(resumed_wall: float = resumed_wall, target: str = target) -> StepRecord | None:
                    return next((r for r in robot.steps() if r.time > resumed_wall and took_part(r, target)), None)

                wait_until(used_again, 30, f"a step with {target} again")
                recoveries.append(round(time.monotonic() - resumed, 3))
                during = [r for r in robot.steps() if frozen_at < r.time < resumed_wall]
                without = sum(not took_part(r, target) for r in during)
                notes.append(
                    f"{target} frozen {seconds:g} s: {len(during)} steps ({without} without it), "
                    f"used again {recoveries[-1]:.2f} s after SIGCONT"
                )
        stopped = [name for name, p in [*processes.items(), ("learner", learner)] if not p.running()]
        if stopped:
            notes.append(f"{PROBLEM}stopped by themselves: {', '.join(stopped)}")
        learner.stop()
    finally:
        for process in processes.values():  # none is left frozen, whatever happened
            process.signal(signal.SIGCONT)
        robot.stop_all()
    check = check_session(robot.data)
    notes += problem_notes(check, robot.logs)
    return FaultReport(
        name="service-hang",
        faults_injected=faults,
        steps_completed=check.steps,
        steps_lost=check.lost,
        steps_duplicated=check.duplicated,
        recovery_seconds=recoveries,
        notes="; ".join(notes),
    )
