"""SIGKILL the learner service at spread-out moments of its step, restart it on the same folder.

The moments, each found on the bus as it happens: while the action is performed (after the
action command), while each sensor is waited for (after its request), while the step is settled,
saved and logged (the last reading just arrived), and right after a step (its record published).
Every restart must resume from the last saved state and leave the log whole (services/learner/
store.py), so replaying the log through a fresh learner meets every state saved at a kill.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

from services.faults.report import FaultReport
from services.faults.session import BusWatch, check_session, problem_notes, start_robot
from services.learner.persistence import load_learner
from services.testing import TestRobot, wait_until

#: moment -> (the message that marks it, the longest wait after it before the kill)
MOMENTS: dict[str, tuple[str, float]] = {
    "acting": ("learner/action", 0.2),  # motion takes 0.25 s
    "talk wait": ("learner/sense/talk", 0.2),  # audio takes 0.25 s
    "distance wait": ("learner/sense/distance", 0.15),
    "emotion wait": ("learner/sense/emotion", 0.15),
    "settling": ("vision/emotion", 0.003),  # the learner scores, saves and logs right now
    "after a step": ("learner/step", 0.0),
}


#: durable, and the state saved every step: a kill can land in the state's save as well as in the log's
LEARNER = {"learner__durable": True, "learner__checkpoint_seconds": 0.0}


def run(work_dir: Path, quick: bool) -> FaultReport:
    rounds = 1 if quick else 3
    folder = work_dir / "learner-kill"
    folder.mkdir(parents=True, exist_ok=True)
    robot = TestRobot(folder)
    draw = random.Random(11)
    recoveries: list[float] = []
    checkpoints = []
    killed_in: dict[str, int] = {}
    watch: BusWatch | None = None
    try:
        start_robot(robot)
        watch = BusWatch(robot)
        learner = robot.start("learner", wait=False, log_name="learner-0", **LEARNER)
        watch.wait_for("learner/step", 0.0, 60)
        for kill in range(rounds * len(MOMENTS)):
            moment = list(MOMENTS)[kill % len(MOMENTS)]
            topic, longest = MOMENTS[moment]
            seen = watch.wait_for(topic, time.monotonic(), 30)
            time.sleep(max(0.0, seen + draw.uniform(0.0, longest) - time.monotonic()))
            learner.kill()
            killed = time.monotonic()
            killed_in[moment] = killed_in.get(moment, 0) + 1
            checkpoints.append(load_learner(robot.data / "learner-frac.json"))
            learner = robot.start("learner", wait=False, log_name=f"learner-{kill + 1}", **LEARNER)
            # back: the restarted learner's first action command (it redoes the step it was killed in)
            recoveries.append(watch.wait_for("learner/action", killed, 60) - killed)
            watch.wait_for("learner/step", killed, 60)  # and it finishes a step before the next kill
        last = checkpoints[-1].step
        wait_until(lambda: len(robot.steps()) >= last + 3, 60, "3 steps after the last restart")
        learner.stop()
    finally:
        if watch is not None:
            watch.close()
        robot.stop_all()
    check = check_session(robot.data, checkpoints)
    notes = [f"killed {', '.join(f'{n} x {m}' for m, n in killed_in.items())}; restart to its first action"]
    notes += problem_notes(check, robot.logs)
    return FaultReport(
        name="learner-kill",
        faults_injected=sum(killed_in.values()),
        steps_completed=check.steps,
        steps_lost=check.lost,
        steps_duplicated=check.duplicated,
        recovery_seconds=[round(r, 3) for r in recoveries],
        notes="; ".join(notes),
    )
