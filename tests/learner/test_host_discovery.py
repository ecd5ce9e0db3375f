"""The learner host's discovery takes a robot only from a key whose robot segment is a robot id.

A real ``LearnerHost`` (``learner.discover``) on a real ``FleetNode``, a client of a Zenoh router on
loopback; the test declares liveliness tokens over its own session (``BusRobots``). A token whose robot
segment is no robot id (``manami/../audio/alive`` would put a session's files one folder above
``learner.data``) is refused, counted and logged once, and nothing is written for it; a robot with a
good id beside it is discovered and learns as usual. ``manami status --all`` shows no row for one.
"""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from protocol import keys
from protocol.messages import Emotion
from services.testing import BusRobots, logged_steps, loopback_router, wait_until
from tests.learner.test_host_waits import serving

pytestmark = pytest.mark.slow

#: robot segments Zenoh takes in a key that are no robot ids
BAD_ROBOTS = ("..", ".", "r1\n", "a" * 65, "r 1", "r1.x")


def test_discovery_refuses_tokens_whose_robot_is_no_robot_id_and_writes_nothing_for_them(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="services.learner.host")
    data = tmp_path / "data" / "learner"  # "..": its sessions' files would land in tmp_path / "data"
    good = "r1"
    with loopback_router() as endpoint, BusRobots(endpoint, answers=(7.0, 50.0, Emotion.NEUTRAL)) as robots:
        with serving(endpoint, data, [], discover=True, steps=2) as host:
            for bad in BAD_ROBOTS:
                robots.up(bad, "audio")
            # waited for before ..'s delete: a token that goes and comes back before the host's
            # subscription reaches the router is one put in its history, not a delete and a put
            wait_until(lambda: host.refused_tokens == len(BAD_ROBOTS), 10, "every bad token refused")
            robots.down("..", "audio")  # its token goes and comes back: still one line in the log
            wait_until(lambda: host.refused_tokens == len(BAD_ROBOTS) + 1, 10, "..'s delete refused")
            robots.up("..", "audio")
            wait_until(lambda: host.refused_tokens == len(BAD_ROBOTS) + 2, 10, "..'s put again refused")
            robots.up(good)
            wait_until(lambda: len(logged_steps(data / good)) == 2, 20, "the good robot's two steps")
            assert sorted(host.sessions) == [good] and not host.failed
    refusals = [r.getMessage() for r in caplog.records if r.getMessage().startswith("refused the liveliness token")]
    # each once, in no set order: tokens declared before the host's subscription reached the router
    # come in its history, in the router's order
    assert sorted(refusals) == sorted(
        f"refused the liveliness token {keys.alive(bad, 'audio')!r}: its robot {bad!r} is not a robot id"
        " (1 to 64 letters, digits, '_' or '-')"
        for bad in BAD_ROBOTS
    )
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["learner"]
    assert sorted(p.name for p in data.iterdir()) == [good]


@pytest.mark.parametrize("bad", BAD_ROBOTS)
def test_adding_a_robot_that_is_no_robot_id_is_refused_naming_it(tmp_path: Path, bad: str) -> None:
    with loopback_router() as endpoint, serving(endpoint, tmp_path / "data", []) as host:
        with pytest.raises(ValueError, match=r"is not a robot id \(1 to 64 letters, digits, '_' or '-'\)"):
            host.add(bad)
        assert not host.sessions
    assert not list(tmp_path.iterdir())  # no folder made, for it or for learner.data


def test_manami_status_shows_no_row_for_a_token_whose_robot_is_no_robot_id() -> None:
    from services.tools.status import robot_rows

    with loopback_router() as endpoint, BusRobots(endpoint) as robots:
        robots.up("r1", "audio")
        for bad in BAD_ROBOTS:
            robots.up(bad, "audio")
        rows = wait_until(lambda: robot_rows(robots.session, timeout=2.0), 10, "r1's row")
    assert [(row.robot, row.alive) for row in rows] == [("r1", ("audio",))]
