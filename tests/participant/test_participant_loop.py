"""The participant's one loop (``services.participant.__main__.main``) on an in-memory node
(``FakeNode``): no router. A single robot is a fleet of one: the same loop is the person of
``robot`` or of each of ``robots``, each answering as its own seeded ``ParticipantCore`` does."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import zenoh

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.messages import PROBE_STEP, ActionCommand, ParticipantResponse
from services.common.fake_node import FakeNode, running
from services.config import load_config
from services.participant.__main__ import main
from services.participant.core import ParticipantCore
from services.participant.settings import PersonParams

CATALOGUE = load_catalogue()
ACTION = CATALOGUE.actions[0]


def command(robot: str, step: int) -> ActionCommand:
    return ActionCommand(robot=robot, step=step, category=CATALOGUE.category_of[0], action=ACTION)


def expected(robot: str, seed: int, steps: int) -> list[ParticipantResponse]:
    """What the robot's own seeded person answers to ``ACTION`` in steps 1..steps."""
    core = ParticipantCore(robot, CATALOGUE, seed, PersonParams())
    return [r for r in (core.respond(command(robot, step)) for step in range(1, steps + 1)) if r is not None]


@contextmanager
def participant_on_fake_node(**overrides: Any) -> Iterator[FakeNode]:
    node = FakeNode("participant")
    config = load_config(overrides={"participant.seed": 7, **overrides}, environ={})
    with running(node, lambda stop: main(config, stop, lambda n, c: node)):
        yield node


def test_one_robot_answers_at_once_recalls_a_missed_response_and_shows_its_stance() -> None:
    with participant_on_fake_node(robot="r1") as node:
        assert node.served == ["r1"]
        assert node.declared == [keys.response("*"), keys.action("*"), keys.response("*")]
        stance = node.query(keys.response("r1"), zenoh.Parameters(f"step={PROBE_STEP}"))
        assert (stance.step, stance.action, stance.distance_cm) == (PROBE_STEP, "", PersonParams().far_cm)
        for step in (1, 2, 2):  # step 2 again: a repeat, ignored and counted stale
            node.deliver(keys.action("r1"), command("r1", step))
        assert node.published(keys.response("r1")) == expected("r1", 7, 2)
        assert node.query(keys.response("r1"), zenoh.Parameters("step=1")) == expected("r1", 7, 1)[0]
        assert node.query(keys.response("r1"), zenoh.Parameters("step=9")) is None
        assert node.query(keys.response("r1"), zenoh.Parameters("step=x")) is None
        assert node.status("r1").stale == 1 and node.steps == {"r1": 2}


def test_two_robots_each_have_their_own_person_seeded_one_after_the_other() -> None:
    with participant_on_fake_node(robots=["r1", "r2"]) as node:
        assert node.served == ["r1", "r2"]
        for step in (1, 2, 3):
            node.deliver(keys.action("r2"), command("r2", step))
        node.deliver(keys.action("r1"), command("r1", 1))
        assert node.deliver(keys.action("r3"), command("r3", 1)) == 0  # another process's robot
        assert node.published(keys.response("r1")) == expected("r1", 7, 1)
        assert node.published(keys.response("r2")) == expected("r2", 8, 3)
        assert node.steps == {"r2": 3, "r1": 1}
        assert node.query(keys.response("r2"), zenoh.Parameters("step=2")) == expected("r2", 8, 2)[1]
