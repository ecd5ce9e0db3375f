"""``running``: the one way the loop tests run a service's loop on a FakeNode, and what it refuses."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest

from services.common.fake_node import FakeNode, running


def loop_of(
    node: FakeNode, code: int = 0, stops_after: float = 0.0, closes: bool = True
) -> Callable[[threading.Event], int]:
    def loop(stop: threading.Event) -> int:
        node.add("r1")
        stop.wait()
        time.sleep(stops_after)  # a loop slow to end
        if closes:
            node.__exit__(None, None, None)
        return code

    return loop


def test_a_loop_that_adds_its_robot_stops_returns_0_and_closes_its_node_passes() -> None:
    node = FakeNode("range")
    with running(node, loop_of(node)) as given:
        assert given is node and node.announced.is_set()
    assert node.closed


@pytest.mark.parametrize(
    ("code", "stops_after", "closes", "said"),
    [
        (1, 0.0, True, "range: its loop returned [1] with its node closed"),
        (0, 0.0, False, "range: its loop returned [0] with its node open"),
        (0, 0.3, True, "range: its loop took 0.3"),
    ],
)
def test_a_loop_that_fails_stops_late_or_leaves_its_node_open_is_refused(
    code: int, stops_after: float, closes: bool, said: str
) -> None:
    node = FakeNode("range")
    with pytest.raises(AssertionError, match=said.replace("[", r"\[").replace("]", r"\]")):
        with running(node, loop_of(node, code, stops_after, closes), stops_within=0.2):
            pass
