"""What ``manami up`` shows of a session: one line a step while steps come at a human pace, one live
status line (rich) when they come faster than anyone could read, and a closing summary.

Everything shown is read from the step log (``StepTail``), not from the learner's output, so the
summary is right after a learner restart and on a folder that resumed an older session.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.messages import StepRecord
from protocol.steplog import describe_step

#: more steps a second than this (over the last few) is faster than a person reads: one live line
READABLE_RATE = 2.0
#: how many steps tell whether they come faster than readable
RATE_WINDOW = 5
#: how many steps the shown rate is measured over
SHOWN_RATE_WINDOW = 50


@dataclass
class SessionSummary:
    """The steps of this run (those after ``resumed_at``, the step the folder held before)."""

    resumed_at: int = 0
    first: int | None = None
    last: int = 0
    steps: int = 0
    reward_sum: float = 0.0
    forgot: int = 0
    degraded: Counter[str] = field(default_factory=Counter)
    degraded_steps: int = 0
    not_done: Counter[str] = field(default_factory=Counter)

    def add(self, record: StepRecord) -> bool:
        """Count ``record``; False (and nothing counted) for a step already counted or from before."""
        if record.step <= max(self.last, self.resumed_at):
            return False
        self.first = record.step if self.first is None else self.first
        self.last = record.step
        self.steps += 1
        self.reward_sum += record.reward
        self.forgot += bool(record.forgot)
        self.degraded.update(record.degraded_sensors)
        self.degraded_steps += bool(record.degraded)
        self.not_done.update(record.missing_actuators)
        return True

    @property
    def mean_reward(self) -> float | None:
        return self.reward_sum / self.steps if self.steps else None

    def lines(self, data: Path, log: Path, restarts: Mapping[str, int], ended: str) -> list[str]:
        """The closing summary, a few plain lines; ``ended``: how (``finished``, ``stopped (Ctrl-C or SIGTERM)``)."""

        def counts(counter: Mapping[str, int]) -> str:
            return ", ".join(f"{name} {n}" for name, n in sorted(counter.items()) if n) or "none"

        if self.steps:
            span = f"steps {self.first}-{self.last}" if self.first != self.last else f"step {self.last}"
            head = (
                f"{self.steps} steps this run ({span}), mean reward {self.mean_reward:+.2f}, "
                f"{self.forgot} forgetting events"
            )
        else:
            head = "no step this run"
        resumed = f" (resumed after step {self.resumed_at})" if self.resumed_at else ""
        return [
            f"manami up: {ended}: {head}{resumed}",
            f"  degraded steps: {self.degraded_steps}" + (f" ({counts(self.degraded)})" if self.degraded_steps else ""),
            f"  actions not done: {counts(self.not_done)}",
            f"  restarts: {counts(restarts)}",
            f"  data: {data} (step log {log.name}, service logs in {data / 'logs'})",
        ]


def step_rate(times: Iterable[float]) -> float | None:
    """Steps a second over records' times (None for fewer than two, or no time passing)."""
    stamps = list(times)
    if len(stamps) < 2 or stamps[-1] <= stamps[0]:
        return None if len(stamps) < 2 else float("inf")
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


class StepView:
    """Shows the steps on ``console`` as they come: lines while human-paced, then a live status line.

    A console that is not a terminal (a pipe, a file) always gets one line a step: nothing is lost.
    """

    def __init__(self, console: Any, categories: tuple[str, ...], summary: SessionSummary) -> None:
        self.console = console
        self.categories = categories
        self.summary = summary
        self.live: Any = None
        self._times: list[float] = []

    def show(self, records: Iterable[StepRecord]) -> None:
        for record in records:
            if not self.summary.add(record):
                continue
            self._times = [*self._times[-(SHOWN_RATE_WINDOW - 1) :], record.time]
            if self.live is None:
                rate = step_rate(self._times[-RATE_WINDOW:])
                fast = len(self._times) >= RATE_WINDOW and rate is not None and rate > READABLE_RATE
                if not (fast and self.console.is_terminal):
                    self.console.print(
                        describe_step(record, self.categories), markup=False, highlight=False, soft_wrap=True
                    )
                    continue
                self._start_live()
        if self.live is not None:
            self.live.update(self.status_line(), refresh=True)

    def status_line(self) -> Any:
        from rich.text import Text

        rate = step_rate(self._times)
        summary = self.summary
        shown = "--" if rate is None else "fast" if rate == float("inf") else f"{rate:.0f}"
        line = Text()
        line.append(f"step {summary.last}", style="bold")
        line.append(f"  {shown} steps/s  mean reward {summary.mean_reward or 0:+.2f}  ")
        line.append(f"degraded {summary.degraded_steps}", style="yellow" if summary.degraded_steps else "")
        line.append(f"  forgot {summary.forgot}")
        return line

    def _start_live(self) -> None:
        from rich.live import Live

        self.console.print(
            "manami up: steps come faster than one can read; one status line from here (every step is in the step log)",
            markup=False,
            highlight=False,
        )
        self.live = Live(self.status_line(), console=self.console, auto_refresh=False, transient=False)
        self.live.start()

    def close(self) -> None:
        if self.live is not None:
            self.live.update(self.status_line(), refresh=True)
            self.live.stop()
            self.live = None
