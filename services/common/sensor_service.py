"""The shape every sensor service shares: a request in, one reading out, through its back-end.

``SensorCore`` is pure (no bus): ``handle(SenseRequest) -> reading``. ``run_sensor_service`` is the
thin process around it: it hears requests and the simulated participant, runs the back-end on the
main thread (a reading may take seconds; Zenoh's callback thread must not wait) and publishes.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any, ClassVar

from protocol import keys
from protocol.bus import fetch
from protocol.codec import BadPayload, decode_checked, encode
from protocol.messages import ParticipantResponse, SenseRequest
from services.common.config import Config
from services.common.participant_feed import ParticipantFeed
from services.common.service import ServiceNode, drain, inbox, make_backend

log = logging.getLogger(__name__)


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
            log.warning("%s: back-end gave %r in step %d (%s); reporting no reading", self.service, value,
                        request.step, exc)
            reading = self.reading(request.step, None)
        return reading


def run_sensor_service(
    config: Config, stop: threading.Event, core_class: type[SensorCore], registry: Mapping[str, str]
) -> int:
    name, sensor, robot = core_class.service, core_class.sensor, config.robot
    feed = ParticipantFeed()
    with make_backend(name, config, registry, participant=feed, bus=config.bus, robot=robot) as backend, ServiceNode(name, config) as node:
        core = core_class(robot, backend)
        node.more_counters += [c for c in [getattr(backend, "bus_counters", None)] if c is not None]
        feed.fetch = lambda step, timeout: fetch(
            node.session, keys.response(robot), ParticipantResponse, f"step={step}", timeout, node.counters
        )
        requests: queue.Queue[tuple[float, SenseRequest]] = inbox()
        publisher = node.publisher(keys.reading(robot, sensor))
        node.subscribe(keys.sense(robot, sensor), SenseRequest, lambda r: requests.put_nowait((time.monotonic(), r)))
        node.subscribe(keys.response(robot), ParticipantResponse, feed.put)
        node.announce()
        for arrived, request in drain(requests, stop):
            waited = time.monotonic() - arrived
            if waited >= request.timeout:  # queued behind a slow reading: the learner has given up on it
                node.counters.count_stale()
                continue
            publisher.put(core.handle(request, waited))
            node.last_step = request.step
    return 0
