"""``FleetNode`` on a real Zenoh router on loopback: what ``add`` declares for a robot (its token,
its keys of the wildcard subscriptions, a publisher per key it puts to), ``remove`` undeclares, and
a robot added again is served again. The router's admin space says which publishers it knows of."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.codec import decode_checked, encode
from protocol.messages import SenseRequest, TalkReading
from services.config import load_config
from services.common.fleet_node import FleetNode, any_robot
from services.testing import loopback_router, wait_until


def published_keys(session: zenoh.Session, zid: str) -> set[str]:
    """The keys the router knows session ``zid`` (a peer or a client of it) has a publisher on."""
    found = set()
    for reply in session.get("@/*/router/publisher/**", timeout=2.0):
        if reply.ok is not None and any(zid in faces for faces in json.loads(reply.ok.payload.to_bytes()).values()):
            found.add(str(reply.ok.key_expr).split("/router/publisher/", 1)[1])
    return found


def robots_with(session: zenoh.Session, key: str, liveliness: bool = False) -> set[str]:
    """The robots whose ``key`` (a wildcard for the robot) answers a get, or holds a token."""
    getter = session.liveliness().get if liveliness else session.get
    return {keys.robot_of_key(str(r.ok.key_expr)) for r in getter(key, timeout=2.0) if r.ok is not None}


def until(send: Callable[[], None], condition: Callable[[], object], what: str) -> None:
    """``send`` again every 0.1 s until ``condition`` (a declaration may still be on its way)."""

    def sent_and_arrived() -> object:
        send()
        return condition()

    wait_until(sent_and_arrived, 10, what, interval=0.1)


def test_a_removed_robot_has_no_token_publisher_or_subscription_left_and_is_served_again_once_added() -> None:
    with (
        loopback_router(adminspace=True) as endpoint,
        open_session(BusSettings(mode="client", connect=(endpoint,))) as other,
    ):
        readings: list[TalkReading] = []
        listener = other.declare_subscriber(
            any_robot(keys.reading("x", "talk")),
            zenoh.handlers.Callback(
                lambda sample: readings.append(decode_checked(sample.payload.to_bytes(), TalkReading)), indirect=False
            ),
        )
        heard: list[SenseRequest] = []
        with FleetNode("audio", load_config(environ={}, overrides={"bus.connect": [endpoint]})) as node:
            node.subscribe(any_robot(keys.sense("x", "talk")), SenseRequest, heard.append)
            node.add("r1")
            node.add("r2")
            zid = str(node.session.zid())
            talk = {robot: keys.reading(robot, "talk") for robot in ("r1", "r2")}

            def put(robots: tuple[str, ...], step: int) -> None:
                """The node puts a reading for each robot, the other side a sense request."""
                for robot in robots:
                    node.put(talk[robot], TalkReading(robot=robot, step=step, seconds=1.0))
                for robot in ("r1", "r2"):
                    request = SenseRequest(robot=robot, step=step, sensor="talk", timeout=1.0)
                    other.put(keys.sense(robot, "talk"), encode(request))

            def reached(messages: list[Any], step: int) -> set[str]:
                return {m.robot for m in list(messages) if m.step == step}

            def both_served(step: int, status: bool = True) -> None:
                """Each robot's messages get through both ways, and r1 is declared on Zenoh."""
                until(
                    lambda: put(("r1", "r2"), step),
                    lambda: reached(heard, step) == reached(readings, step) == {"r1", "r2"},
                    f"both robots' messages each way (step {step})",
                )
                assert published_keys(other, zid) == set(talk.values())
                assert robots_with(other, keys.alive("*", "audio"), liveliness=True) == {"r1", "r2"}
                if status:
                    assert robots_with(other, keys.status("*", "audio")) == {"r1", "r2"}
                assert node.declared("r1") == {
                    "publishers": (talk["r1"],),
                    "subscriptions": (keys.sense("r1", "talk"),),
                }

            both_served(1)

            assert node.status("r1").received and node.status("r1").step == 0
            node.last_step["r1"] = 1
            node.remove("r1")
            # what the node counted of r1 goes with it (a host whose robots come and go does not grow)
            status = node.status("r1")
            assert (status.received, status.dropped, status.step) == ({}, {}, 0) and "r1" not in node.last_step
            assert node.declared("r1") == {"publishers": (), "subscriptions": ()} and node.robots == {"r2"}
            wait_until(lambda: published_keys(other, zid) == {talk["r2"]}, 10, "r1's publisher undeclared")
            wait_until(
                lambda: robots_with(other, keys.alive("*", "audio"), liveliness=True) == {"r2"}, 10, "r1's token gone"
            )
            assert robots_with(other, keys.status("*", "audio")) == {"r2"}
            # r1's request put first, r2's after it on the same link: once r2's is in, r1's was dropped
            until(lambda: put(("r2",), 2), lambda: "r2" in reached(heard, 2), "r2's request after r1 left")
            assert reached(heard, 2) == {"r2"}
            assert node.status("r1").received == {}  # nothing of r1's counted either
            # a late answer for r1 still goes out, through no publisher kept for it
            until(lambda: put(("r1",), 3), lambda: "r1" in reached(readings, 3), "a put for r1 after it left")
            assert node.declared("r1") == {"publishers": (), "subscriptions": ()}
            assert published_keys(other, zid) == {talk["r2"]}

            node.add("r1")
            both_served(4, status=False)
        listener.undeclare()


def test_the_publishers_of_the_keys_named_by_publishes_are_declared_with_their_robot_before_any_put() -> None:
    """A first put would declare its publisher in the middle of a robot's step (at 1,000 robots that
    held up every other robot's step): ``publishes`` has ``add`` declare them, for robots already
    served too, and ``remove`` undeclare them."""
    with (
        loopback_router(adminspace=True) as endpoint,
        open_session(BusSettings(mode="client", connect=(endpoint,))) as other,
        FleetNode("audio", load_config(environ={}, overrides={"bus.connect": [endpoint]})) as node,
    ):
        zid = str(node.session.zid())
        node.add("r1")
        node.publishes(any_robot(keys.reading("x", "talk")))
        node.add("r2")
        talk = {robot: keys.reading(robot, "talk") for robot in ("r1", "r2")}
        assert node.declared("r1")["publishers"] == (talk["r1"],)
        assert node.declared("r2")["publishers"] == (talk["r2"],)
        wait_until(lambda: published_keys(other, zid) == set(talk.values()), 10, "both publishers, no put made")
        node.remove("r1")
        assert node.declared("r1")["publishers"] == ()
        wait_until(lambda: published_keys(other, zid) == {talk["r2"]}, 10, "r1's publisher undeclared")


def test_a_robot_removed_and_added_while_its_answers_are_put_on_another_thread_raises_nowhere() -> None:
    """Zenoh's binding refuses an undeclare during a put through the same publisher on another thread
    ("Already borrowed"): before ``remove`` took the robot's publishers' lock, 6 removes in 800 raised
    so (at load 5). A put meeting a removed robot is a plain put, as a late answer's."""
    with (
        loopback_router() as endpoint,
        FleetNode("audio", load_config(environ={}, overrides={"bus.connect": [endpoint]})) as node,
    ):
        node.publishes(any_robot(keys.reading("x", "talk")))
        node.add("r1")
        failures: list[tuple[str, Exception]] = []
        puts = 0
        stop = threading.Event()

        def flood() -> None:
            nonlocal puts
            while not stop.is_set():
                puts += 1
                try:
                    node.put(keys.reading("r1", "talk"), TalkReading(robot="r1", step=puts, seconds=1.0))
                except Exception as exc:
                    failures.append(("put", exc))

        putter = threading.Thread(target=flood, daemon=True)
        putter.start()
        try:
            for _ in range(400):
                try:
                    node.remove("r1")
                except Exception as exc:
                    failures.append(("remove", exc))
                node.add("r1")
        finally:
            stop.set()
            putter.join(10)
        assert not failures and not putter.is_alive() and puts > 400
        assert node.declared("r1")["publishers"] == (keys.reading("r1", "talk"),)


def test_a_put_heard_by_its_own_session_can_be_answered_with_a_put_on_the_putting_thread() -> None:
    """Zenoh hands a put to the session's own subscribers on the putting thread, inside the put: the
    robot's publishers' lock is reentrant (with a plain lock this put never returned)."""
    with (
        loopback_router() as endpoint,
        FleetNode("audio", load_config(environ={}, overrides={"bus.connect": [endpoint]})) as node,
    ):
        node.add("r1")
        talk = keys.reading("r1", "talk")
        heard: list[tuple[int, int]] = []  # (step, thread)

        def answer(sample: zenoh.Sample) -> None:
            step = decode_checked(sample.payload.to_bytes(), TalkReading).step
            heard.append((step, threading.get_ident()))
            if step == 1:
                node.put(talk, TalkReading(robot="r1", step=2, seconds=1.0))

        listener = node.session.declare_subscriber(talk, zenoh.handlers.Callback(answer, indirect=False))
        node.put(talk, TalkReading(robot="r1", step=1, seconds=1.0))
        assert heard == [(1, threading.get_ident()), (2, threading.get_ident())]
        listener.undeclare()
