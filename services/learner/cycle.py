"""The interaction cycle of DESIGN.md as a pure state machine: typed events in, messages out.

One step: choose and send the action command; wait for motion and voice to report done; ask for
talk, then distance, then emotion, one after the other (the paper's order); then settle the step
(``settle_step``: score, S_{t+1}, reward, update, timers, forgetting) into a StepRecord.

Every wait has a deadline. A service that is not alive (no liveliness token) is not waited for; one
that dies while waited for stops the wait at once. A sensor that gives no reading by its deadline,
or answers "no reading", gives its neutral term and the step is marked degraded (the service's name
in ``degraded_sensors``). A reading that arrives before it is asked for (``manami inject`` can send
a whole step at once) is kept for its step and used without asking.

Operator controls (``ControlCommand``) are events too: ``pause`` lets the step under way complete
and then ``may_begin`` is false until ``resume``; ``stop`` does the same and then ``stopping`` tells
the shell to end the session (everything is already saved step by step); a ``marker`` goes into the
record of the step under way, or of the next step when none is; ``rest`` is motion's, not ours.

The core has no bus and no clock of its own: the caller passes ``now`` (monotonic seconds), feeds
events to ``handle``, calls ``expire`` when ``deadline`` passes and publishes what they return.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable, Container, Iterable
from typing import Any

import msgspec

from protocol import keys
from protocol.catalogue import Catalogue
from protocol.messages import (
    SENSOR_OF_READING,
    SENSORS,
    ActionCommand,
    ActuatorDone,
    ControlCommand,
    Marker,
    Reading,
    SenseRequest,
    StepRecord,
    reading_value,
)
from services.common.config import Deadlines
from services.learner.algorithms import Choice, Learner
from services.learner.step import settle_step

#: readings and done reports kept for steps not reached yet (inject may send them early)
EARLY_LIMIT = 256
#: how far ahead an early one may be: one for step 10**12 would otherwise hold its place forever
#: (only steps already passed are cleared), and 256 of them would refuse every real early reading
EARLY_STEPS = 64


class Phase(enum.Enum):
    IDLE = "idle"
    ACTING = "acting"
    SENSING = "sensing"
    DONE = "done"


class Liveliness(msgspec.Struct, frozen=True):
    """Event: a service's token appeared (``up``) or vanished."""

    service: str
    up: bool


Event = ActuatorDone | Reading | Liveliness | ControlCommand


def robot_away(alive: Container[str], expected: Iterable[str]) -> str | None:
    """Why no step can be taken now, else ``None``.

    A step needs one of the ``expected`` actuators to present the action and one of the
    ``expected`` sensors to see the answer. While all of either are gone (the robot unreachable: a
    cut network, its router away), the learner waits rather than learn from steps nobody saw; one
    sensor or actuator away only degrades the step.
    """
    wanted = set(expected)
    for kind, services in (("actuator", keys.ACTUATOR_SERVICES), ("sensor", keys.SENSOR_SERVICES)):
        named = [s for s in services if s in wanted]
        if named and not any(s in alive for s in named):
            return f"no {kind} is alive ({', '.join(named)})"
    return None


class InteractionCycle:
    """Drives a learner one step at a time over events. ``alive``: the services up right now."""

    def __init__(
        self,
        learner: Learner,
        robot: str,
        deadlines: Deadlines,
        alive: Container[str],
        clock: Callable[[], float] | None = None,
        expected: Iterable[str] = (*keys.SENSOR_SERVICES, *keys.ACTUATOR_SERVICES),
    ) -> None:
        self.learner = learner
        self.robot = robot
        self.deadlines = deadlines
        self.alive = alive
        self.expected = tuple(expected)  # the services a step needs (robot_away); the learner's wait_for
        self.abandoned = 0
        self._rng_before: Any = None
        self.clock = clock  # wall clock for the record's time; None: settle_step's default
        self.phase = Phase.IDLE
        self.deadline: float | None = None
        self.finished: StepRecord | None = None
        self.stale = 0
        self._step = 0
        self._choice: Choice | None = None
        self._pending_actuators: set[str] = set()
        self._missing_actuators: list[str] = []
        self._sensor_index = 0
        self._values: dict[str, Any] = {}
        self._degraded: list[str] = []
        self._early_readings: dict[tuple[str, int], Reading] = {}
        self._early_done: dict[tuple[str, int], ActuatorDone] = {}
        self.paused = False
        self.stopping = False
        self._markers: list[Marker] = []

    @property
    def step(self) -> int:
        """The step in progress (or just finished)."""
        return self._step

    @property
    def may_begin(self) -> bool:
        """Whether a new step may be presented: not while paused, nor once a stop was asked for."""
        return not (self.paused or self.stopping)

    @property
    def pending_markers(self) -> tuple[Marker, ...]:
        """Markers heard since the last record, waiting for the next one."""
        return tuple(self._markers)

    @property
    def catalogue(self) -> Catalogue:
        return self.learner.catalogue

    # --- the step ---------------------------------------------------------------------------
    def begin(self, now: float) -> list[Any]:
        """Start the next step: choose, and the action command to publish."""
        if self.phase not in (Phase.IDLE, Phase.DONE):
            raise RuntimeError(f"step {self._step} is still {self.phase.value}")
        if not self.may_begin:
            raise RuntimeError(f"step {self.learner.step + 1} may not begin: the operator asked to "
                               f"{'stop' if self.stopping else 'pause'}")
        self._step = self.learner.step + 1
        self._drop_old_early()
        self._rng_before = self.learner.rng.getstate()
        self._choice = choice = self.learner.choose(self.learner.state)
        self.finished = None
        self._values = {}
        self._degraded = []
        self._missing_actuators = []
        self._sensor_index = 0
        self._pending_actuators = set()
        for service in keys.ACTUATOR_SERVICES:
            early = self._early_done.pop((service, self._step), None)
            if early is not None:
                if not early.ok:
                    self._missing_actuators.append(service)
            elif service in self.alive:
                self._pending_actuators.add(service)
            else:  # not running: the action was not performed by it
                self._missing_actuators.append(service)
        command = ActionCommand(
            robot=self.robot, step=self._step, category=choice.category, action=self.catalogue.action(choice.action)
        )
        out: list[Any] = [command]
        self.phase = Phase.ACTING
        self.deadline = now + self.deadlines.actuators
        if not self._pending_actuators:
            out += self._sense_next(now)
        return out

    def handle(self, event: Event, now: float) -> list[Any]:
        """Feed one event; returns the messages to publish (a SenseRequest, the StepRecord, or none)."""
        if isinstance(event, Liveliness):
            return self._on_liveliness(event, now)
        if isinstance(event, ActuatorDone):
            return self._on_done(event, now)
        if isinstance(event, ControlCommand):
            return self._on_control(event)
        return self._on_reading(event, now)

    def expire(self, now: float) -> list[Any]:
        """The deadline passed: give up on what is waited for, go on."""
        if self.deadline is None or now < self.deadline:
            return []
        if self.phase is Phase.ACTING:
            self._missing_actuators += sorted(self._pending_actuators)
            self._pending_actuators.clear()
            return self._sense_next(now)
        if self.phase is Phase.SENSING:
            return self._give_up_sensor(now)
        return []

    # --- events -----------------------------------------------------------------------------
    def _on_liveliness(self, event: Liveliness, now: float) -> list[Any]:
        if event.up:
            return []
        if self.phase in (Phase.ACTING, Phase.SENSING) and robot_away(self.alive, self.expected) is not None:
            self._abandon()
            return []
        if self.phase is Phase.ACTING and event.service in self._pending_actuators:
            self._pending_actuators.discard(event.service)
            self._missing_actuators.append(event.service)
            return [] if self._pending_actuators else self._sense_next(now)
        if self.phase is Phase.SENSING and keys.SERVICE_OF_SENSOR[self._waiting_sensor()] == event.service:
            return self._give_up_sensor(now)
        return []

    def _on_control(self, command: ControlCommand) -> list[Any]:
        if command.command == "pause":
            self.paused = True
        elif command.command == "resume":
            self.paused = False
        elif command.command == "stop":
            self.stopping = True
        elif command.command == "marker":
            stamp = command.time or (self.clock or time.time)()
            self._markers.append(Marker(time=stamp, note=command.note, source=command.source))
        return []

    def _on_done(self, done: ActuatorDone, now: float) -> list[Any]:
        if done.step > self._step or (done.step == self._step and self.phase is Phase.IDLE):
            self._keep_early(self._early_done, (done.service, done.step), done)
            return []
        if done.step < self._step or self.phase is not Phase.ACTING or done.service not in self._pending_actuators:
            self.stale += 1
            return []
        self._pending_actuators.discard(done.service)
        if not done.ok:
            self._missing_actuators.append(done.service)
        return [] if self._pending_actuators else self._sense_next(now)

    def _on_reading(self, reading: Reading, now: float) -> list[Any]:
        sensor = SENSOR_OF_READING[type(reading)]
        if reading.step < self._step or (reading.step == self._step and sensor in self._values):
            self.stale += 1
            return []
        waiting = self.phase is Phase.SENSING and reading.step == self._step and self._waiting_sensor() == sensor
        if not waiting:
            if reading.step == self._step and self.phase is Phase.DONE:
                self.stale += 1
                return []
            self._keep_early(self._early_readings, (sensor, reading.step), reading)
            return []
        self._take(sensor, reading_value(reading))
        self._sensor_index += 1
        return self._sense_next(now)

    def _abandon(self) -> None:
        """The robot went away mid-step: undo the choice, so the same step is taken once it is back
        (as a learner restarted from its checkpoint would). Nothing was learned or logged."""
        self.learner.rng.setstate(self._rng_before)
        self.phase = Phase.IDLE
        self.deadline = None
        self.finished = None
        self.abandoned += 1

    # --- sensing ----------------------------------------------------------------------------
    def _waiting_sensor(self) -> str:
        return SENSORS[self._sensor_index]

    def _take(self, sensor: str, value: Any) -> None:
        self._values[sensor] = value
        if value is None:
            self._degraded.append(keys.SERVICE_OF_SENSOR[sensor])

    def _give_up_sensor(self, now: float) -> list[Any]:
        self._take(self._waiting_sensor(), None)
        self._sensor_index += 1
        return self._sense_next(now)

    def _sense_next(self, now: float) -> list[Any]:
        """Ask the next sensor that is up and has not answered yet; settle when none is left."""
        self.phase = Phase.SENSING
        while self._sensor_index < len(SENSORS):
            sensor = SENSORS[self._sensor_index]
            early = self._early_readings.pop((sensor, self._step), None)
            if early is not None:
                self._take(sensor, reading_value(early))
            elif keys.SERVICE_OF_SENSOR[sensor] not in self.alive:
                self._take(sensor, None)
            else:
                timeout = self.deadlines.sensor(sensor)
                self.deadline = now + timeout + self.deadlines.grace
                return [SenseRequest(robot=self.robot, step=self._step, sensor=sensor, timeout=timeout)]
            self._sensor_index += 1
        return [self._settle()]

    def _settle(self) -> StepRecord:
        assert self._choice is not None
        extra = {} if self.clock is None else {"clock": self.clock}
        record = settle_step(
            self.learner,
            self._choice,
            self._values.get("talk"),
            self._values.get("distance"),
            self._values.get("emotion"),
            robot=self.robot,
            degraded_sensors=self._degraded,
            missing_actuators=self._missing_actuators,
            markers=self._markers,
            **extra,
        )
        self._markers = []
        self.finished = record
        self.phase = Phase.DONE
        self.deadline = None
        return record

    # --- early arrivals ---------------------------------------------------------------------
    def _keep_early(self, store: dict[tuple[str, int], Any], key: tuple[str, int], item: Any) -> None:
        if key[1] > self.learner.step + EARLY_STEPS or len(store) >= EARLY_LIMIT:
            self.stale += 1
            return
        store[key] = item

    def _drop_old_early(self) -> None:
        for store in (self._early_readings, self._early_done):
            for key in [k for k in store if k[1] < self._step]:
                del store[key]
                self.stale += 1
