"""Re-run a step log through a fresh learner: proof that a session's log and state belong together.

With the same seed, a learner makes the same choices; fed the logged readings it must reach the
logged states and, at the end, exactly the saved Q-table, timers, penalty count and RNG state.
A session that crashed and resumed replays as if it never stopped.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable

from protocol.messages import StepRecord
from services.learner.algorithms import Learner
from services.learner.step import settle_step


class ReplayMismatch(AssertionError):
    """The log does not follow from the learner's rules; names the step and what differs."""


def replay(records: Iterable[StepRecord], learner: Learner) -> Learner:
    """Advance ``learner`` (fresh, same seed and parameters) through ``records``; returns it."""
    for record in records:
        if record.step != learner.step + 1:
            raise ReplayMismatch(f"step {record.step} follows step {learner.step}: a step is missing or repeated")
        choice = learner.choose(learner.state)
        if (choice.category, choice.action) != (record.category, record.action) or learner.state != record.state:
            raise ReplayMismatch(
                f"step {record.step}: the learner chooses {choice.action!r} in state {learner.state}, "
                f"the log has {record.action!r} in state {record.state}"
            )
        again = settle_step(
            learner,
            choice,
            record.talk_seconds,
            record.distance_cm,
            record.emotion,
            robot=record.robot,
            degraded_sensors=record.degraded_sensors,
            clock=functools.partial(float, record.time),
            missing_actuators=record.missing_actuators,
            markers=record.markers,
            not_sensed=record.not_sensed or (),
        )
        if again != record:
            differ = ", ".join(
                f"{name} {getattr(again, name)!r} (logged {getattr(record, name)!r})"
                for name in record.__struct_fields__
                if getattr(again, name) != getattr(record, name)
            )
            raise ReplayMismatch(f"step {record.step}: replayed, the learner's rules give {differ}")
    return learner
