"""What every fault scenario shares: a robot of real processes, a watch on its bus, and the proof
that a session folder came through whole (every step once, and a state the log leads to)."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from protocol import keys
from protocol import services as services_table
from protocol.bus import BusSettings, open_session
from protocol.codec import decode_json
from protocol.messages import StepRecord
from protocol.steplog import step_log_path
from services.learner.algorithms import Learner, make_learner
from services.learner.persistence import load_learner
from services.learner.replay import ReplayMismatch, replay
from services.testing import TestRobot

#: the services around the learner (the participant, which stands in for the person, first)
ROBOT_SERVICES = tuple(sorted(services_table.ROBOT_SERVICES, key=lambda name: name != "participant"))

#: simulated back-ends that take a little time, so each phase of a step lasts long enough to hit
PACED = {
    "motion__options__seconds_per_motion": 0.25,
    "audio__options__delay": 0.25,
    "range__options__delay": 0.2,
    "vision__options__delay": 0.2,
}


def start_robot(robot: TestRobot, services: Sequence[str] = ROBOT_SERVICES, paced: bool = True) -> None:
    """The router and ``services``, each announced before this returns."""
    robot.start("router")
    for name in services:
        robot.start(name, **_paced_for(name) if paced else {})


def _paced_for(name: str) -> dict[str, Any]:
    return {key: value for key, value in PACED.items() if key.startswith(f"{name}__")}


def restart_service(robot: TestRobot, name: str, log_name: str, paced: bool = True, wait: bool = True) -> Any:
    return robot.start(name, wait=wait, log_name=log_name, **_paced_for(name) if paced else {})


class BusWatch:
    """Every message of one robot as it passes (a peer beside the router): arrival time and key."""

    def __init__(self, robot: TestRobot) -> None:
        self.robot = robot.id
        self._session = open_session(BusSettings(connect=(robot.endpoint,)))
        self._cond = threading.Condition()
        self.events: list[tuple[float, str, bytes]] = []
        self._subscriber = self._session.declare_subscriber(
            keys.everything(robot.id), zenoh.handlers.Callback(self._on_sample, indirect=False)
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr).removeprefix(keys.prefix(self.robot) + "/")
        with self._cond:
            self.events.append((time.monotonic(), topic, sample.payload.to_bytes()))
            self._cond.notify_all()

    def wait_for(self, topic: str, after: float, timeout: float) -> float:
        """When the first message on ``topic`` (``learner/action``) after ``after`` arrived."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                found = None
                for arrived, seen, _ in reversed(self.events):
                    if arrived <= after:
                        break
                    if seen == topic:
                        found = arrived
                if found is not None:
                    return found
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no message on {topic} within {timeout:g} s")
                self._cond.wait(left)

    def close(self) -> None:
        self._subscriber.undeclare()
        self._session.close()


class SessionCheck(msgspec.Struct, kw_only=True):
    """How a session folder came through: the counts a FaultReport needs, and what was wrong."""

    steps: int
    lost: int
    duplicated: int
    problems: list[str]


def same_learner(a: Learner, b: Learner) -> str | None:
    """What differs between two learners' whole state (``None``: nothing)."""
    for what, get in (
        ("Q-table", lambda x: x.q.tolist()),
        ("timers", lambda x: list(x.tau)),
        ("penalty count", lambda x: x.penalty_count),
        ("state", lambda x: x.state),
        ("step", lambda x: x.step),
        ("RNG", lambda x: x.rng.getstate()),
    ):
        if get(a) != get(b):
            return f"{what} differs ({get(a)!r:.80} vs {get(b)!r:.80})"
    return None


def check_session(
    folder: Path, checkpoints: Sequence[Learner] = (), algorithm: str = "frac", seed: int | None = 0
) -> SessionCheck:
    """Count the steps of a finished session's log: lost (the state has them, the log not; or a
    line half-written), twice (a step number again; or logged beyond the state, so it will run
    again). Then replay the log through a fresh learner with the session's seed: it must meet each
    of ``checkpoints`` (states saved at the kills) and the final state exactly."""
    problems: list[str] = []
    log_path = step_log_path(folder, algorithm)
    records: list[StepRecord] = []
    torn = 0
    data = log_path.read_bytes() if log_path.exists() else b""
    for number, line in enumerate(data.splitlines(keepends=True), start=1):
        try:
            if not line.endswith(b"\n"):
                raise msgspec.DecodeError("no newline")
            records.append(decode_json(line, StepRecord))
        except msgspec.DecodeError as exc:
            torn += 1
            problems.append(f"{log_path.name}:{number}: half-written or not a step ({exc})")
    saved = load_learner(folder / f"learner-{algorithm}.json")
    steps = [r.step for r in records]
    unique = set(steps)
    ahead = sorted(s for s in unique if s > saved.step)
    missing = sorted(set(range(1, saved.step + 1)) - unique)
    duplicated = len(steps) - len(unique) + len(ahead)
    if missing:
        problems.append(f"steps {missing[:10]} are in the learner state but not in the log")
    if len(steps) != len(unique):
        problems.append(f"step numbers logged twice: {sorted({s for s in steps if steps.count(s) > 1})[:10]}")
    if ahead:
        problems.append(f"steps {ahead[:10]} are logged but not in the learner state")
    if not problems:
        due = {c.step: c for c in checkpoints}
        learner = make_learner(algorithm, seed=seed)
        try:
            for record in records:
                replay([record], learner)
                expected = due.get(learner.step)
                if expected is not None and (differs := same_learner(learner, expected)):
                    problems.append(f"the state saved at a kill (step {learner.step}) is not the log's: {differs}")
            if differs := same_learner(learner, saved):
                problems.append(f"the final state is not the one the log leads to: {differs}")
        except ReplayMismatch as exc:
            problems.append(f"replay: {exc}")
    return SessionCheck(steps=len(unique), lost=len(missing) + torn, duplicated=duplicated, problems=problems)


def tracebacks(folder: Path) -> list[str]:
    """The service logs under ``folder`` that hold a Python traceback (something crashed)."""
    return sorted(p.name for p in folder.rglob("*.log") if "Traceback" in p.read_text(errors="replace"))


#: how a report's notes mark what must not happen (``manami faults`` exits 1 on it)
PROBLEM = "PROBLEM: "


def problem_notes(check: SessionCheck, logs: Path) -> list[str]:
    """What went wrong in a session, as notes: the check's findings and any crashed service."""
    return [PROBLEM + p for p in check.problems] + [f"{PROBLEM}traceback in {n}" for n in tracebacks(logs)]
