"""The shape every sensor service shares: a request in, one reading out, through its back-end.

``SensorCore`` is pure (no bus): ``handle(SenseRequest) -> reading``. ``run_sensor_service`` is the
thin process around it: it hears requests and the simulated participant, runs the back-end on the
main thread (a reading may take seconds; Zenoh's callback thread must not wait) and publishes.
When the service stops, a reading in progress is cut short: the participant feed and the back-end's
``cancel()`` (if it has one; called from another thread) end their waits at once.

With ``robots`` set, one process serves the simulated sensor of each of them (``serve_fleet``): a
request is answered as soon as its robot's participant response is in (on Zenoh's thread), never
waiting on another robot's; one whose response does not come by its timeout gets "no reading".
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

from protocol import keys
from protocol.bus import fetch
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import PROBE_STEP, ParticipantResponse, SenseRequest
from services.common.config import RobotConfig
from services.common.backends import BackendError
from services.common.fleet_node import FleetNode, any_robot
from services.common.participant_feed import ParticipantFeed, SimulatedSensor
from services.common.service import POLL_SECONDS, ServiceNode, drain, inbox, make_backend, open_backend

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
    config: RobotConfig, stop: threading.Event, core_class: type[SensorCore], registry: Mapping[str, str]
) -> int:
    if config.robots:
        return serve_fleet(config, stop, core_class, registry)
    name, sensor, robot = core_class.service, core_class.sensor, config.robot
    feed = ParticipantFeed()
    with (
        open_backend(name, config, registry, participant=feed, bus=config.bus, robot=robot) as backend,
        ServiceNode(name, config) as node,
    ):
        core = core_class(robot, backend)
        describe = getattr(backend, "describe", None)
        if describe is not None:  # which device, model and detector this run's readings come from
            described = str(describe())
            log.info("%s%s%s", name, BACKEND_SAID, described)
            node.core_details = lambda: {"backend": described}
        node.more_counters += [c for c in [getattr(backend, "bus_counters", None)] if c is not None]

        def cancel_on_stop() -> None:  # a reading in progress (up to its deadline) must not hold up the stop
            stop.wait()
            feed.cancel()
            cancel = getattr(backend, "cancel", None)
            if cancel is not None:
                cancel()

        threading.Thread(target=cancel_on_stop, name=f"{name}-cancel", daemon=True).start()
        feed.fetch = lambda step, timeout: fetch(
            node.session, keys.response(robot), ParticipantResponse, f"step={step}", timeout, node.counters
        )
        requests: queue.Queue[tuple[float, SenseRequest]] = inbox()
        publisher = node.publisher(keys.reading(robot, sensor))
        # a simulated reading whose response is in takes microseconds: answered on Zenoh's thread
        # (the request's or, when the request came first, the response's), it saves the hand-over
        # to the main thread; anything that may wait goes there
        at_once = isinstance(backend, SimulatedSensor) and not backend.delay
        parked = ParkedRequests({robot: feed})

        def answer(request: SenseRequest, waited: float = 0.0) -> None:
            publisher.put(core.handle(request, waited))
            node.last_step = request.step

        def on_request(request: SenseRequest) -> None:
            if not at_once:
                requests.put_nowait((time.monotonic(), request))
            elif parked.request(request, time.monotonic() + PUSH_GRACE):
                answer(request)

        def on_response(response: ParticipantResponse) -> None:
            waited = parked.response(response)
            if waited is not None:
                answer(waited)

        node.subscribe(keys.sense(robot, sensor), SenseRequest, on_request)
        node.subscribe(keys.response(robot), ParticipantResponse, on_response)
        node.announce()
        # a request parked past PUSH_GRACE: its response was missed, the back-end asks for it
        while at_once and not stop.wait(PUSH_GRACE):
            for deadline, request in parked.expired(time.monotonic()):
                answer(request, time.monotonic() - deadline + PUSH_GRACE)
        for arrived, request in drain(requests, stop):
            waited = time.monotonic() - arrived
            if waited >= request.timeout:  # queued behind a slow reading: the learner has given up on it
                node.counters.count_stale()
                continue
            answer(request, waited)
    return 0


def serve_fleet(
    config: RobotConfig, stop: threading.Event, core_class: type[SensorCore], registry: Mapping[str, str]
) -> int:
    """The simulated sensor of every robot in ``config.robots``, from one process.

    Each robot has its own participant feed, back-end and core. A request whose response is not in
    yet waits (for at most its timeout) without holding up anyone else's; a response that arrives
    answers the request waiting for it at once. Both are handled where they arrive, on Zenoh's
    thread: a simulated reading whose response is in takes microseconds, and a hand-over to the
    main thread cost each step a thread switch per sensor (tens of ms at the tail on a busy
    machine). The main thread only gives "no reading" to what waited past its timeout.
    """
    name, sensor = core_class.service, core_class.sensor
    cores: dict[str, SensorCore] = {}
    feeds: dict[str, ParticipantFeed] = {}
    for robot in config.robots:
        feeds[robot] = ParticipantFeed()
        backend = make_backend(name, config, registry, participant=feeds[robot])
        if not isinstance(backend, SimulatedSensor) or backend.delay:
            raise BackendError(
                f"robots: {name} serves several robots only with its simulated back-end and no delay (a device"
                f" serves one robot); got {type(backend).__name__}"
            )
        cores[robot] = core_class(robot, backend)
    parked = ParkedRequests(feeds)
    probes: queue.Queue[SenseRequest] = inbox()
    with FleetNode(name, config) as node:
        for robot, feed in feeds.items():  # a presence probe's stance is asked for, never pushed
            feed.fetch = lambda step, timeout, robot=robot: fetch(
                node.session, keys.response(robot), ParticipantResponse, f"step={step}", timeout, node.counters
            )

        def answer(request: SenseRequest) -> None:
            node.put(keys.reading(request.robot, sensor), cores[request.robot].handle(request))
            node.last_step[request.robot] = request.step

        def on_request(request: SenseRequest) -> None:
            if request.step == PROBE_STEP:  # the learner asks whether anyone is there: a query, not on Zenoh's thread
                with contextlib.suppress(queue.Full):
                    probes.put_nowait(request)
                return
            if parked.request(request, time.monotonic() + request.timeout):
                answer(request)

        def on_response(response: ParticipantResponse) -> None:
            waited = parked.response(response)
            if waited is not None:
                answer(waited)

        node.subscribe(any_robot(keys.sense("x", sensor)), SenseRequest, on_request)
        node.subscribe(any_robot(keys.response("x")), ParticipantResponse, on_response)
        node.publishes(any_robot(keys.reading("x", sensor)))
        for robot in cores:
            node.add(robot)
        while not stop.is_set():  # what waited past its timeout gets "no reading"
            try:
                answer(probes.get(timeout=POLL_SECONDS))
            except queue.Empty:
                pass
            for _, request in parked.expired(time.monotonic()):
                node.put(keys.reading(request.robot, sensor), cores[request.robot].reading(request.step, None))
                node.counters.count_stale()
    return 0
