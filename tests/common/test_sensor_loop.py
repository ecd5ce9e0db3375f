"""The sensors' one loop (``run_sensor_service``) on an in-memory node (``FakeNode``): no router. A
single robot is a fleet of one: the same loop serves ``robot`` or each of ``robots``, with the real
range core on its simulated back-end; the test plays the learner and the participant."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from protocol import keys
from protocol.messages import PROBE_STEP, DistanceReading, Emotion, ParticipantResponse, SenseRequest
from services.common.backends import BackendError
from services.common.fake_node import FakeNode, running
from services.common.sensor_service import PUSH_GRACE, run_sensor_service
from services.config import load_config
from services.range.backends import BACKENDS
from services.range.core import RangeCore


def request(robot: str, step: int, timeout: float = 5.0) -> SenseRequest:
    return SenseRequest(robot=robot, step=step, sensor="distance", timeout=timeout)


def response(robot: str, step: int, cm: float) -> ParticipantResponse:
    return ParticipantResponse(
        robot=robot, step=step, action="a", talk_seconds=3.0, distance_cm=cm, emotion=Emotion.HAPPY, engagement=0.5
    )


def readings(node: FakeNode, robot: str, count: int) -> list[tuple[int, float | None]]:
    return [(r.step, r.cm) for r in node.wait_published(keys.reading(robot, "distance"), count)]


@contextmanager
def range_on_fake_node(**overrides: Any) -> Iterator[FakeNode]:
    """The range service on a FakeNode until the block ends; it must stop at once and return 0."""
    node = FakeNode("range", robot=overrides.get("robot", "manami"))
    config = load_config(overrides=overrides, environ={})

    def loop(stop: threading.Event) -> int:
        return run_sensor_service(config, stop, RangeCore, BACKENDS, lambda n, c: node)

    with running(node, loop, stops_within=1.0):  # a reading in progress is cut short
        yield node


def test_one_robot_declares_its_own_keys_answers_either_order_and_asks_for_a_missed_response() -> None:
    with range_on_fake_node(robot="r1") as node:
        assert node.served == ["r1"]
        assert node.declared == [keys.sense("*", "distance"), keys.response("*"), keys.reading("*", "distance")]
        node.deliver(keys.response("r1"), response("r1", 1, 40.0))
        node.deliver(keys.sense("r1", "distance"), request("r1", 1))  # its response in: answered at once
        assert readings(node, "r1", 1) == [(1, 40.0)]
        node.deliver(keys.sense("r1", "distance"), request("r1", 2))  # before its response: answered by it
        node.deliver(keys.response("r1"), response("r1", 2, 55.5))
        assert readings(node, "r1", 2)[1] == (2, 55.5)
        # a response never pushed: after PUSH_GRACE the main thread reads, its feed asking the participant
        node.fetch_answer = lambda key, parameters: response("r1", 3, 70.0) if parameters == "step=3" else None
        node.deliver(keys.sense("r1", "distance"), request("r1", 3))
        assert readings(node, "r1", 3)[2] == (3, 70.0)
        assert (keys.response("r1"), "step=3") in node.fetched
        status = node.status("r1")
        assert (status.step, status.stale) == (3, 0)
        assert status.backend == "simulated: the simulated participant's responses"


def test_one_robot_with_a_slow_back_end_reads_on_the_main_thread_and_skips_what_queued_past_its_timeout() -> None:
    with range_on_fake_node(robot="r1", **{"range.options": {"delay": 0.3}}) as node:
        for step in (1, 2):
            node.deliver(keys.response("r1"), response("r1", step, 30.0 + step))
        node.deliver(keys.sense("r1", "distance"), request("r1", 1))
        node.deliver(keys.sense("r1", "distance"), request("r1", 2, timeout=0.2))  # behind step 1's 0.3 s
        node.deliver(keys.sense("r1", "distance"), request("r1", 3))
        node.deliver(keys.response("r1"), response("r1", 3, 33.0))
        assert readings(node, "r1", 2) == [(1, 31.0), (3, 33.0)]
        assert node.status("r1").stale == 1
        # step 4's response never comes: its reading waits up to 30 s, and the stop cuts it short
        node.deliver(keys.sense("r1", "distance"), request("r1", 4, timeout=30.0))
        while (keys.response("r1"), "step=4") not in node.fetched:
            time.sleep(0.01)


def test_two_robots_each_answered_on_its_own_and_one_unanswered_gets_no_reading_at_its_timeout() -> None:
    with range_on_fake_node(robots=["r1", "r2"]) as node:
        assert node.served == ["r1", "r2"]
        node.deliver(keys.sense("r2", "distance"), request("r2", 1, timeout=0.3))  # its response never comes
        node.deliver(keys.sense("r1", "distance"), request("r1", 1))
        node.deliver(keys.response("r1"), response("r1", 1, 20.0))
        assert readings(node, "r1", 1) == [(1, 20.0)]  # not held up by r2's
        began = time.monotonic()
        assert readings(node, "r2", 1) == [(1, None)]
        assert time.monotonic() - began > 0.3 - PUSH_GRACE - 0.05  # given its whole timeout, not a grace
        assert node.fetched == []  # a fleet's main thread asks no one
        assert [node.status(r).stale for r in ("r1", "r2")] == [1, 1]  # the node's count, as before
        assert node.deliver(keys.sense("r3", "distance"), request("r3", 1)) == 0  # another process's robot
        # a probe is read on the main thread, its stance asked for
        node.fetch_answer = lambda key, parameters: (
            response("r2", PROBE_STEP, 120.0) if key.startswith("manami/r2/") else None
        )
        node.deliver(keys.sense("r2", "distance"), request("r2", PROBE_STEP, timeout=1.0))
        assert readings(node, "r2", 2)[1] == (PROBE_STEP, 120.0)
        assert node.published(keys.reading("r1", "distance")) == [DistanceReading(robot="r1", step=1, cm=20.0)]


def test_several_robots_are_refused_a_back_end_that_takes_time() -> None:
    config = load_config(overrides={"robots": ["r1", "r2"], "range.options": {"delay": 0.5}}, environ={})
    with pytest.raises(BackendError, match="range serves several robots only with its simulated back-end and no"):
        run_sensor_service(config, threading.Event(), RangeCore, BACKENDS, lambda n, c: FakeNode(n))
