"""Cut the network between the robot and the PC, then restore it.

The robot's router, sensors, actuators and the simulated participant run in one network namespace,
the learner in another (``manami run learner --connect`` as on a PC), joined by a veth pair. Both
ends of the link go down for a while (a cable pulled, Wi-Fi lost) and come up again. A cut shorter
than the link lease (3 s) loses nothing: TCP delivers late, and at most the step in progress
degrades past its deadlines. A longer one ends the lease: the learner hears every service go, closes
the step in progress degraded, waits, and goes on once the link and the tokens are back.
Recovery: from the link's return to the first whole step settled after it.
"""

from __future__ import annotations

import functools
import subprocess
import time
from pathlib import Path

from protocol.messages import StepRecord
from services.faults.report import FaultReport
from services.faults.session import PROBLEM, ROBOT_SERVICES, check_session, problem_notes
from services.testing import TestRobot, TwoHosts, wait_until


def _says_up(log: Path, name: str) -> bool:
    """Whether service ``name``'s log says it is up."""
    return log.exists() and f"{name} up for robot" in log.read_text()


def skipped(reason: str) -> FaultReport:
    return FaultReport(name="network-cut", notes=f"skipped: {reason}")


def run(work_dir: Path, quick: bool) -> FaultReport:
    reason = TwoHosts.unavailable()
    if reason:
        return skipped(reason)
    cuts = (1.0, 5.0) if quick else (1.0, 2.0, 5.0, 8.0)
    folder = work_dir / "network-cut"
    folder.mkdir(parents=True, exist_ok=True)
    hosts = TwoHosts()
    try:
        hosts.setup()
    except subprocess.CalledProcessError as exc:
        hosts.teardown()
        return skipped(f"network namespaces are not available here: {exc.stderr.decode().strip()}")
    robot = TestRobot(folder)
    recoveries: list[float] = []
    notes: list[str] = []
    try:
        router = f"tcp/{hosts.robot_ip}:{robot.port}"
        robot_side = robot.spawn(
            "up",
            "--only",
            ",".join(("router", *ROBOT_SERVICES)),
            "--listen",
            router,
            "--insecure",  # plain TCP between two namespaces of this machine, an isolated test network
            "--data",
            str(folder / "robot"),
            name="robot-host",
            wrapper=hosts.run_in(hosts.robot),
        )
        for name in ROBOT_SERVICES:
            log = folder / "robot" / "logs" / f"{name}.log"
            wait_until(functools.partial(_says_up, log, name), 30, f"{name} on the robot host")
        learner = robot.spawn(
            "run",
            "learner",
            "--connect",
            router,
            "--set",
            "learner.step_interval=0.1",
            name="learner",
            wrapper=hosts.run_in(hosts.pc),
        )
        wait_until(lambda: len(robot.steps()) >= 5, 60, "5 steps over the link")
        for cut in cuts:
            cut_at = time.time()
            hosts.cut()
            time.sleep(cut)
            hosts.restore()
            restored = time.time()

            def whole_step_after(restored: float = restored) -> StepRecord | None:
                return next(
                    (r for r in robot.steps() if r.time > restored and not r.degraded and not r.missing_actuators), None
                )

            first = wait_until(whole_step_after, 60, f"a whole step after a {cut:g} s cut")
            recoveries.append(round(first.time - restored, 3))
            during = [r for r in robot.steps() if cut_at < r.time <= first.time and r is not first]
            hit = sum(1 for r in during if r.degraded or r.missing_actuators)
            notes.append(
                f"cut {cut:g} s: {len(during)} steps in between ({hit} degraded), whole again "
                f"{recoveries[-1]:.2f} s after the link"
            )
        waits = learner.log_text().count("waiting before step")
        notes.append(f"the learner waited for the robot {waits} time(s)")
        stopped = [p.name for p in (robot_side, learner) if not p.running()]
        if stopped:
            notes.append(f"{PROBLEM}stopped by themselves: {', '.join(stopped)}")
        learner.stop()
    finally:
        robot.stop_all()
        hosts.teardown()
    check = check_session(robot.data)
    notes += problem_notes(check, folder)
    return FaultReport(
        name="network-cut",
        faults_injected=len(cuts),
        steps_completed=check.steps,
        steps_lost=check.lost,
        steps_duplicated=check.duplicated,
        recovery_seconds=recoveries,
        notes="; ".join(notes),
    )
