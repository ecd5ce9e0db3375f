"""The interaction cycle of docs/design.md as a pure state machine: typed events in, messages out.

One step: choose and send the action command; wait for the actuators (motion, voice) to report
done; ask each sensor of the sensor table (protocol/sensors.py) in its order, one after the other
(the paper's: talk, then distance, then emotion); then settle the step (``settle_readings``: score,
S_{t+1}, reward, update, timers, forgetting) into a StepRecord.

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
Between steps, ``wait_if_away`` puts the cycle in its AWAY phase while the robot is unreachable
(``robot_away``); it leaves it by itself when a liveliness event or an ``expire`` finds it back.
A step whose readings say nobody is there (``Presence``, services/learner/presence.py) is not
settled: it is undone, as one the robot left mid-way, and the cycle goes AWAY at once. While it is
AWAY for that, ``expire`` asks the sensors that see a person (``PROBED``) again and again, for step 0
(no step's number: a late answer can never be taken for a step's), with no action; the first
reading that shows someone ends the wait (``back_with`` says what it showed).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable, Container, Iterable
from typing import Any, cast

import msgspec

from protocol.catalogue import Catalogue
from protocol.keys import AVATAR
from protocol.messages import (
    PROBE_STEP,
    ActionCommand,
    ActuatorDone,
    ControlCommand,
    Marker,
    SenseRequest,
    Sensor,
    StepRecord,
)
from protocol.sensors import SENSORS, SensorTable, StepReading
from protocol.services import ACTUATOR_SERVICES
from services.learner.algorithms import Choice, Learner
from services.learner.presence import PROBED, Presence
from services.learner.settings import Deadlines, LearnerSettings
from services.learner.step import settle_readings

__all__ = ["Deadlines", "Event", "InteractionCycle", "Liveliness", "Phase", "robot_away", "waiting_to_begin"]

#: readings and done reports kept for steps not reached yet (inject may send them early)
EARLY_LIMIT = 256
#: how far ahead an early one may be: one for step 10**12 would otherwise hold its place forever
#: (only steps already passed are cleared), and 256 of them would refuse every real early reading
EARLY_STEPS = 64
#: seconds between one round of presence probes answered (or timed out) and the next
PROBE_PAUSE = 1.0


class Phase(enum.Enum):
    IDLE = "idle"
    AWAY = "away"  # between steps: the robot is unreachable, or nobody is there; no step is begun
    ACTING = "acting"
    SENSING = "sensing"
    DONE = "done"


class Liveliness(msgspec.Struct, frozen=True):
    """Event: a service's token appeared (``up``) or vanished."""

    service: str
    up: bool


#: a reading is any message type of the sensor table; an operator's control is an event too
Event = ActuatorDone | StepReading | Liveliness | ControlCommand


class Returns:
    """How often services came back after their liveliness token had gone (a restart, a link back)."""

    def __init__(self) -> None:
        self._seen: set[str] = set()
        self.count = 0

    def observe(self, service: str, up: bool) -> None:
        if up:
            self.count += service in self._seen
            self._seen.add(service)


def robot_away(
    alive: Container[str],
    expected: Iterable[str],
    sensors: SensorTable = SENSORS,
    actuators: tuple[str, ...] = ACTUATOR_SERVICES,
    needed: Iterable[str] = (),
) -> str | None:
    """Why no step can be taken now, else ``None``.

    A step needs one of the ``expected`` actuators to present the action and one of the
    ``expected`` sensors to see the answer. While all of either are gone (the robot unreachable: a
    cut network, its router away), the learner waits rather than learn from steps nobody saw; one
    sensor or actuator away only degrades the step. ``needed``: tokens without which nobody is there
    at all (``learner.begin_with``: the avatar page, the browser body's camera, microphone, arms and
    voice): while one is gone the learner waits too, rather than learn -5 a step from an empty room.
    """
    missing = [name for name in needed if name not in alive]
    if missing:
        return "the avatar page is closed" if missing == [AVATAR] else f"no {', '.join(missing)}"
    wanted = set(expected)
    for kind, services in (("actuator", actuators), ("sensor", sensors.services)):
        named = [s for s in services if s in wanted]
        if named and not any(s in alive for s in named):
            return f"no {kind} is alive ({', '.join(named)})"
    return None


def waiting_to_begin(alive: Container[str], begin_with: Iterable[str]) -> str | None:
    """Why the session cannot begin yet (a ``begin_with`` token is not up), else ``None``.

    It holds before the first step; an avatar page that goes away later puts the cycle in its AWAY
    phase (``robot_away``'s ``needed``), which its return ends.
    """
    missing = [name for name in begin_with if name not in alive]
    if not missing:
        return None
    if missing == [AVATAR]:
        return "waiting for a browser: open the avatar page"
    return f"waiting for {', '.join(missing)}"


class InteractionCycle:
    """Drives a learner one step at a time over events. ``alive``: the services up right now.

    ``sensors``: the sensors a step asks, in order; ``actuators``: the services that perform an action.
    """

    def __init__(
        self,
        learner: Learner,
        robot: str,
        deadlines: Deadlines,
        alive: Container[str],
        clock: Callable[[], float] | None = None,
        expected: Iterable[str] | None = None,
        sensors: SensorTable = SENSORS,
        actuators: tuple[str, ...] = ACTUATOR_SERVICES,
        needed: Iterable[str] = (),
        presence: Presence | None = None,
        not_sensed: Iterable[str] = (),
    ) -> None:
        """``needed``: the tokens without which no step is taken (``robot_away``), nor finished.
        ``presence``: the rule that finds nobody there (default: ``Presence()``, 3 empty steps).
        ``not_sensed``: sensors of ``sensors`` never asked (no consent): a step has their neutral
        term, is not degraded by them, and names them in its record; a reading of one is stale."""
        self.not_sensed = tuple(not_sensed)
        unknown = [name for name in self.not_sensed if name not in sensors.names]
        if unknown:
            raise ValueError(f"not_sensed: no sensor {unknown}; the sensors are {list(sensors.names)}")
        if self.not_sensed:
            sensors = SensorTable(tuple(spec for spec in sensors if spec.name not in self.not_sensed))
        self.sensors = sensors
        self.actuators = actuators
        if expected is None:
            expected = (*sensors.services, *actuators)
        self.learner = learner
        self.robot = robot
        self.deadlines = deadlines
        self.alive = alive
        self.expected = tuple(expected)  # the services a step needs (robot_away); the learner's wait_for
        self.needed = tuple(needed)
        self.presence = Presence() if presence is None else presence
        self.absent: str | None = None  # why nobody is there (the cycle is AWAY until someone is seen)
        self.back_with: str | None = None  # what the reading that ended the last absence showed
        self._probes: dict[str, float] = {}  # presence probes under way: sensor -> deadline
        self._probe_at = 0.0  # when the next round of probes may go
        self.abandoned = 0
        self._rng_before: Any = None
        self.clock = clock  # wall clock for the record's time; None: settle_step's default
        self.phase = Phase.IDLE
        self.deadline: float | None = None
        self.finished: StepRecord | None = None
        self.stale = 0
        self.away: str | None = None  # why the robot is away (phase AWAY), else None
        self._before_away = Phase.IDLE
        self._step = 0
        self._choice: Choice | None = None
        self._pending_actuators: set[str] = set()
        self._missing_actuators: list[str] = []
        self._sensor_index = 0
        self._values: dict[str, Any] = {}
        self._degraded: list[str] = []
        self._early_readings: dict[tuple[str, int], StepReading] = {}
        self._early_done: dict[tuple[str, int], ActuatorDone] = {}
        self.paused = False
        self.stopping = False
        self._markers: list[Marker] = []

    @classmethod
    def from_settings(
        cls, learner: Learner, robot: str, settings: LearnerSettings, alive: Container[str]
    ) -> InteractionCycle:
        """The cycle a learner's settings describe (its deadlines, waits, presence rule, sensors left out)."""
        return cls(
            learner,
            robot,
            settings.deadlines,
            alive,
            expected=settings.wait_for,
            needed=settings.begin_with,
            presence=settings.presence(),
            not_sensed=settings.not_sensed,
        )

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
            raise RuntimeError(
                f"step {self.learner.step + 1} may not begin: the operator asked to "
                f"{'stop' if self.stopping else 'pause'}"
            )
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
        for service in self.actuators:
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
        """The deadline passed: give up on what is waited for, go on. AWAY: look again whether the
        robot is back (the caller calls this when no event came for a while)."""
        if self.phase is Phase.AWAY:
            return self._look_again(now)
        if self.deadline is None or now < self.deadline:
            return []
        if self.phase is Phase.ACTING:
            self._missing_actuators += sorted(self._pending_actuators)
            self._pending_actuators.clear()
            return self._sense_next(now)
        if self.phase is Phase.SENSING:
            return self._give_up_sensor(now)
        return []

    # --- the robot away ---------------------------------------------------------------------
    def wait_if_away(self) -> str | None:
        """Between steps: whether the robot is away (why, else ``None``); if it is, the cycle is in
        the AWAY phase until it is back. Events fed meanwhile are kept or counted stale as ever."""
        if self.phase is Phase.AWAY:
            return self.away
        if self.phase not in (Phase.IDLE, Phase.DONE):
            raise RuntimeError(f"step {self._step} is still {self.phase.value}")
        away = self._away()
        if away is not None:
            self._before_away, self.phase, self.away = self.phase, Phase.AWAY, away
        return away

    def _robot_away(self) -> str | None:
        return robot_away(self.alive, self.expected, self.sensors, self.actuators, self.needed)

    def _away(self) -> str | None:
        """Why no step is begun: the robot unreachable first, then nobody there."""
        return self._robot_away() or self.absent

    def _look_again(self, now: float) -> list[Any]:
        """AWAY: the robot back? Nobody there: the next round of presence probes, when due."""
        out = self._probe(now) if self.absent is not None else []
        self._back_if_reachable()
        return out

    def _back_if_reachable(self) -> None:
        self.away = self._away()
        if self.away is None:
            self.phase = self._before_away
            self.deadline = None

    # --- nobody there -----------------------------------------------------------------------
    def _nobody_there(self, now: float) -> bool:
        """At the end of a step's sensing: if its readings say nobody is there, undo the step (it is
        neither learned nor logged) and go AWAY until someone is seen."""
        why = self.presence.step(self._values)
        if why is None or not self._can_probe():
            return False
        self._abandon()
        self.absent = f"nobody is there ({why}; step {self._step} is not learned)"
        self.back_with = None
        self._probes.clear()
        self._probe_at = now + PROBE_PAUSE
        self._before_away, self.phase, self.away = Phase.IDLE, Phase.AWAY, self.absent
        self.deadline = self._probe_at
        return True

    def _can_probe(self) -> bool:
        """Whether a sensor that sees a person comes back is one this robot has (``expected``): a
        robot without range and vision could never see anyone again, so it learns every step."""
        return any(s in self.sensors.names and self.sensors[s].service in self.expected for s in PROBED)

    def _probe(self, now: float) -> list[SenseRequest]:
        """AWAY, nobody there: the next round of presence probes once the last one is over."""
        for sensor in [s for s, due in self._probes.items() if now >= due]:
            del self._probes[sensor]  # no answer by its deadline: it saw no one
            if not self._probes:
                self._probe_at = now + PROBE_PAUSE
        out: list[SenseRequest] = []
        if not self._probes and now >= self._probe_at and self._robot_away() is None:
            for sensor in PROBED:
                if sensor not in self.sensors.names or self.sensors[sensor].service not in self.alive:
                    continue
                timeout = self.deadlines.sensor(sensor, self.sensors[sensor].deadline)
                self._probes[sensor] = now + timeout + self.deadlines.grace
                out.append(
                    SenseRequest(robot=self.robot, step=PROBE_STEP, sensor=cast(Sensor, sensor), timeout=timeout)
                )
            if not out:  # no sensor that sees a person is up: its token's return brings a round
                self._probe_at = now + PROBE_PAUSE
        self.deadline = min(self._probes.values(), default=self._probe_at)
        return out

    def _on_probe(self, sensor: str, value: Any, now: float) -> list[Any]:
        if self._probes.pop(sensor, None) is None:
            self.stale += 1  # not asked for now (a round that timed out)
            return []
        if self.presence.shows_someone(sensor, value):
            self.back_with = f"a face ({value})" if sensor == "emotion" else f"something in range ({value:g} cm)"
            self.absent = None
            self.presence.back()
            self._probes.clear()  # their late answers, for step 0, are stale
            self._back_if_reachable()
            return []
        if not self._probes:
            self._probe_at = now + PROBE_PAUSE
        self.deadline = min(self._probes.values(), default=self._probe_at)
        return []

    def _resting(self) -> Phase:
        """The phase between steps, AWAY or not: events are handled as in the phase before it."""
        return self._before_away if self.phase is Phase.AWAY else self.phase

    # --- events -----------------------------------------------------------------------------
    def _on_liveliness(self, event: Liveliness, now: float) -> list[Any]:
        if self.phase is Phase.AWAY:
            return self._look_again(now)
        if event.up:
            return []
        if self.phase in (Phase.ACTING, Phase.SENSING) and self._robot_away() is not None:
            self._abandon()
            return []
        if self.phase is Phase.ACTING and event.service in self._pending_actuators:
            self._pending_actuators.discard(event.service)
            self._missing_actuators.append(event.service)
            return [] if self._pending_actuators else self._sense_next(now)
        if self.phase is Phase.SENSING and self.sensors[self._waiting_sensor()].service == event.service:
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
        if done.step > self._step or (done.step == self._step and self._resting() is Phase.IDLE):
            self._keep_early(self._early_done, (done.service, done.step), done)
            return []
        if done.step < self._step or self.phase is not Phase.ACTING or done.service not in self._pending_actuators:
            self.stale += 1
            return []
        self._pending_actuators.discard(done.service)
        if not done.ok:
            self._missing_actuators.append(done.service)
        return [] if self._pending_actuators else self._sense_next(now)

    def _on_reading(self, reading: StepReading, now: float) -> list[Any]:
        try:
            spec = self.sensors.of_reading(reading)
        except KeyError:  # a sensor this session does not ask (not_sensed): nobody waits for it
            self.stale += 1
            return []
        sensor = spec.name
        if self.phase is Phase.AWAY and self.absent is not None and reading.step == PROBE_STEP:
            return self._on_probe(sensor, spec.value(reading), now)
        if reading.step < self._step or (reading.step == self._step and sensor in self._values):
            self.stale += 1
            return []
        waiting = self.phase is Phase.SENSING and reading.step == self._step and self._waiting_sensor() == sensor
        if not waiting:
            if reading.step == self._step and self._resting() is Phase.DONE:
                self.stale += 1
                return []
            self._keep_early(self._early_readings, (sensor, reading.step), reading)
            return []
        self._take(sensor, spec.value(reading))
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
        return self.sensors.names[self._sensor_index]

    def _take(self, sensor: str, value: Any) -> None:
        self._values[sensor] = value
        if value is None:
            self._degraded.append(self.sensors[sensor].service)

    def _give_up_sensor(self, now: float) -> list[Any]:
        self._take(self._waiting_sensor(), None)
        self._sensor_index += 1
        return self._sense_next(now)

    def _sense_next(self, now: float) -> list[Any]:
        """Ask the next sensor that is up and has not answered yet; settle when none is left."""
        self.phase = Phase.SENSING
        while self._sensor_index < len(self.sensors):
            spec = self.sensors.sensors[self._sensor_index]
            sensor = spec.name
            early = self._early_readings.pop((sensor, self._step), None)
            if early is not None:
                self._take(sensor, spec.value(early))
            elif spec.service not in self.alive:
                self._take(sensor, None)
            else:
                timeout = self.deadlines.sensor(sensor, spec.deadline)
                self.deadline = now + timeout + self.deadlines.grace
                # a sensor of an extended table is not in the Sensor literal of the bus contract
                return [SenseRequest(robot=self.robot, step=self._step, sensor=cast(Sensor, sensor), timeout=timeout)]
            self._sensor_index += 1
        if self._nobody_there(now):
            return []
        return [self._settle()]

    def _settle(self) -> StepRecord:
        assert self._choice is not None
        record = settle_readings(
            self.learner,
            self._choice,
            self._values,
            robot=self.robot,
            degraded_sensors=self._degraded,
            missing_actuators=self._missing_actuators,
            sensors=self.sensors,
            clock=time.time if self.clock is None else self.clock,
            markers=self._markers,
            not_sensed=self.not_sensed,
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
