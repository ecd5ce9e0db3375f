"""The shape every sensor service shares: a request in, one reading out, through its back-end.

``SensorCore`` is pure (no bus): ``handle(SenseRequest) -> reading``. ``run_sensor_service`` is the
thin process around it: it hears requests and the simulated participant, runs the back-end on the
main thread (a reading may take seconds; Zenoh's callback thread must not wait) and publishes.
When the service stops, a reading in progress is cut short: the participant feed and the back-end's
``cancel()`` (if it has one; called from another thread) end their waits at once.

A single robot is a fleet of one: the same loop serves ``config.robot``, or with ``robots`` set the
simulated sensor of each of them; a request is then answered as soon as its robot's participant
response is in (on Zenoh's thread), never waiting on another robot's; one whose response does not
come by its timeout gets "no reading".
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, NamedTuple

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import PROBE_STEP, ParticipantResponse, SenseRequest
from services.common.config import RobotConfig
from services.common.backends import BackendError
from services.common.fleet_node import robots_node, served_robots
from services.common.participant_feed import ParticipantFeed, SimulatedSensor
from services.common.service import INBOX_SIZE, POLL_SECONDS, Node, backend_counters, inbox, open_backend

log = logging.getLogger(__name__)


#: how a sensor service's log names its back-end (device, model, detector, with the models' hashes),
#: once each start: ``<service>: back-end <description>``; ``manami up``'s session summary reads it back
BACKEND_SAID = ": back-end "


def backend_said(service: str, log_text: str) -> str | None:
    """The back-end the last start of ``service`` named in its log ``log_text``; ``None`` if none did."""
    said = None
    for line in log_text.splitlines():
        at = line.find(f"{service}{BACKEND_SAID}")
        if at >= 0:
            said = line[at + len(service) + len(BACKEND_SAID) :].strip()
    return said


class SensorCore:
    """Turns a request into a reading with ``backend``; a reading out of range becomes ``None``."""

    service: ClassVar[str]
    sensor: ClassVar[str]

    def __init__(self, robot: str, backend: Any) -> None:
        self.robot = robot
        self.backend = backend
        self.rejected = 0

    def read(self, step: int, timeout: float) -> Any:
        raise NotImplementedError

    def reading(self, step: int, value: Any) -> Any:
        raise NotImplementedError

    def valid(self, value: Any) -> bool:
        return isinstance(value, int | float) and math.isfinite(value) and value >= 0

    def handle(self, request: SenseRequest, waited: float = 0.0) -> Any:
        """The reading for ``request``; ``waited``: seconds it queued here (taken off its timeout)."""
        try:
            value = self.read(request.step, max(0.0, request.timeout - waited))
        except Exception as exc:  # a failing device gives "no reading", the step goes on degraded
            log.warning("%s: back-end failed in step %d: %s", self.service, request.step, exc)
            value = None
        if value is not None and not self.valid(value):
            self.rejected += 1
            log.warning("%s: back-end gave %r in step %d; reporting no reading", self.service, value, request.step)
            value = None
        reading = self.reading(request.step, value)
        try:  # a reading the learner would refuse (20,000 cm) would leave it waiting until its deadline
            decode_checked(encode(reading), type(reading))
        except BadPayload as exc:
            self.rejected += 1
            log.warning(
                "%s: back-end gave %r in step %d (%s); reporting no reading", self.service, value, request.step, exc
            )
            reading = self.reading(request.step, None)
        return reading


#: how long a simulated request waits for its pushed response before the main thread takes it (and
#: asks the participant for the response: a service just restarted may have missed the push); also
#: how often it looks
PUSH_GRACE = 0.05


class Parked(NamedTuple):
    deadline: float
    request: SenseRequest


class ParkedRequests:
    """Simulated sense requests whose participant response is not in yet, one a robot.

    The response's arrival answers its request at once, on the thread it arrives on (a request
    often comes before its response: the action reaches the participant and, through the actuators
    and the learner, the first sensor at about the same time; handing it to the main thread cost
    that step a thread switch). Parked past its deadline, a request is the caller's: ``expired``
    takes it out, so that one answer only is ever given."""

    def __init__(self, feeds: Mapping[str, ParticipantFeed]) -> None:
        self.feeds = feeds
        # the feeds with ``_waiting``: a request and its response may arrive on two threads
        self._lock = threading.Lock()
        self._waiting: dict[str, Parked] = {}  # robot -> its request whose response is not in yet

    def request(self, request: SenseRequest, deadline: float) -> bool:
        """Whether ``request`` can be answered now (its response is in); else it waits for it."""
        with self._lock:
            if self.feeds[request.robot].has(request.step):
                return True
            self._waiting[request.robot] = Parked(deadline, request)
            return False

    def response(self, response: ParticipantResponse) -> SenseRequest | None:
        """Keep ``response``; the request it answers, if one waited for it (to be answered now)."""
        with self._lock:
            self.feeds[response.robot].put(response)
            parked = self._waiting.get(response.robot)
            if parked is None or parked.request.step != response.step:
                return None
            del self._waiting[response.robot]
        return parked.request

    def expired(self, now: float) -> list[Parked]:
        """Take out the requests that waited past their deadline."""
        with self._lock:
            expired = [parked for parked in self._waiting.values() if parked.deadline <= now]
            for parked in expired:
                del self._waiting[parked.request.robot]
        return expired


def run_sensor_service(
    config: RobotConfig,
    stop: threading.Event,
    core_class: type[SensorCore],
    registry: Mapping[str, str],
    node_factory: Callable[[str, RobotConfig], Node] = robots_node,
) -> int:
    """The sensor of each robot served (``served_robots``: ``config.robot``, or each of ``config.robots``),
    from one node (``node_factory``: a ``FakeNode`` in tests, services/common/fake_node.py).

    Each robot has its own participant feed, back-end and core. A simulated reading whose response is
    in takes microseconds: it is answered on Zenoh's thread, the request's or, when the request came
    first, the response's (a hand-over to the main thread cost each step a thread switch per sensor,
    tens of ms at the tail on a busy machine). Anything that may wait (a device, a simulated delay, a
    presence probe, whose stance is asked for) is read on the main thread, one request after another:
    so only one robot's sensor may have a device or a delay (``several_robots_refused``).

    A request parked for its response waits ``grace`` for it. Serving one robot, the main thread then
    reads it, its back-end asking the participant (a service just restarted may have missed the push);
    serving several, the main thread asks no one (a wait there would hold up every other robot's
    reading), so the request waits its whole timeout and then gets "no reading", counted as stale.
    """
    name, sensor = core_class.service, core_class.sensor
    robots = served_robots(config)
    feeds = {robot: ParticipantFeed() for robot in robots}
    with contextlib.ExitStack() as stack:
        backends: dict[str, Any] = {}
        for robot in robots:
            backends[robot] = backend = stack.enter_context(
                open_backend(name, config, registry, participant=feeds[robot], bus=config.bus, robot=robot)
            )
            if len(robots) > 1 and not answers_at_once(backend):
                raise BackendError(
                    f"robots: {name} serves several robots only with its simulated back-end and no delay (a"
                    f" device serves one robot); got {type(backend).__name__}"
                )
        node = stack.enter_context(node_factory(name, config))
        cores = {robot: core_class(robot, backend) for robot, backend in backends.items()}
        described: dict[str, str] = {}
        said: set[str] = set()  # each line once, however many robots share it
        for robot, backend in backends.items():
            describe = getattr(backend, "describe", None)
            if describe is not None:  # which device, model and detector this run's readings come from
                described[robot] = str(describe())
                if described[robot] not in said:
                    said.add(described[robot])
                    log.info("%s%s%s", name, BACKEND_SAID, described[robot])
        node.details = lambda robot: {"backend": described[robot]} if robot in described else {}
        node.more_counters += backend_counters(backends.values())

        def cancel_on_stop() -> None:  # a reading in progress (up to its deadline) must not hold up the stop
            stop.wait()
            for feed in feeds.values():
                feed.cancel()
            for backend in backends.values():
                cancel = getattr(backend, "cancel", None)
                if cancel is not None:
                    cancel()

        threading.Thread(target=cancel_on_stop, name=f"{name}-cancel", daemon=True).start()
        for robot, feed in feeds.items():
            feed.fetch = lambda step, timeout, robot=robot: node.fetch(
                keys.response(robot), ParticipantResponse, f"step={step}", timeout
            )
        requests: queue.Queue[tuple[float, SenseRequest]] = inbox(max(INBOX_SIZE, 4 * len(robots)))
        at_once = all(answers_at_once(backend) for backend in backends.values())
        parked = ParkedRequests(feeds)
        one_robot = len(robots) == 1

        def grace(request: SenseRequest) -> float:
            return PUSH_GRACE if one_robot else request.timeout

        def answer(request: SenseRequest, waited: float = 0.0) -> None:
            node.put(keys.reading(request.robot, sensor), cores[request.robot].handle(request, waited))
            node.stepped(request.robot, request.step)

        def on_request(request: SenseRequest) -> None:
            if not at_once or request.step == PROBE_STEP:  # a probe's stance is asked for: not on Zenoh's thread
                requests.put_nowait((time.monotonic(), request))
            elif parked.request(request, time.monotonic() + grace(request)):
                answer(request)

        def on_response(response: ParticipantResponse) -> None:
            waited = parked.response(response)
            if waited is not None:
                answer(waited)

        node.subscribe(keys.sense("*", sensor), SenseRequest, on_request)
        node.subscribe(keys.response("*"), ParticipantResponse, on_response)
        node.publishes(keys.reading("*", sensor))
        for robot in robots:
            node.add(robot)
        while not stop.is_set():
            try:
                arrived, request = requests.get(timeout=PUSH_GRACE if at_once else POLL_SECONDS)
            except queue.Empty:
                pass
            else:
                waited = time.monotonic() - arrived
                if waited >= request.timeout:  # queued behind a slow reading: the learner has given up on it
                    node.counters.count_stale()
                else:
                    answer(request, waited)
            for deadline, request in parked.expired(time.monotonic()):
                waited = time.monotonic() - deadline + grace(request)
                if waited < request.timeout:  # its response missed: the back-end asks the participant for it
                    answer(request, waited)
                    continue
                node.put(keys.reading(request.robot, sensor), cores[request.robot].reading(request.step, None))
                node.stepped(request.robot, request.step)
                node.counters.count_stale()
    return 0


def answers_at_once(backend: Any) -> bool:
    """Whether ``backend``'s reading takes no time once its response is in: the simulated one, no delay."""
    return isinstance(backend, SimulatedSensor) and not backend.delay
