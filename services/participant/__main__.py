"""``python -m services.participant`` (or ``manami run participant``): the simulated person.

The single source of truth for the person on a machine without one: the simulated back-ends of
audio, range and vision read its responses from the bus. By default it answers in simulated time
(a 9 s talk is reported at once); ``participant.paced`` (``manami up --paced``) makes it answer after
talking that long, like a person. A single robot is a fleet of one: the same loop is the person of
``config.robot``, or with ``robots`` set of every robot, each with a seed of its own; paced answers
are kept in a queue by the time they are due, so one person's long talk never holds up another's.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.messages import PROBE_STEP, ActionCommand, ParticipantResponse
from services.participant.settings import ParticipantConfig
from services.common.fleet_node import Parameters, robots_node, served_robots
from services.common.service import POLL_SECONDS, Node, end_process
from services.participant.core import ParticipantCore

log = logging.getLogger(__name__)

#: how many past steps' responses the participant can tell again (``participant/response?step=N``)
RECALL_STEPS = 32


def asked_step(text: str | None) -> int | None:
    """The step of a ``participant/response?step=N`` query; ``None`` for anything but a step number.

    At most 10 digits: ``int`` of a hostile 5,000-digit "step" raises (Python's digit limit), and a
    traceback logged for every such query would be a flood of its own.
    """
    if text is None or not text.isascii() or not text.isdigit() or len(text) > 10:
        return None
    return int(text)


def person_seed(seed: int | None, index: int) -> int | None:
    """The seed of the ``index``-th robot's person: one seed in the config gives each its own person."""
    return None if seed is None else seed + index


def main(
    config: ParticipantConfig,
    stop: threading.Event,
    node_factory: Callable[[str, ParticipantConfig], Node] = robots_node,
) -> int:
    """The person of each robot served (``served_robots``: ``config.robot``, or each of ``config.robots``),
    from one node (``node_factory``: a ``FakeNode`` in tests, services/common/fake_node.py).

    A command is answered where it arrives, on Zenoh's thread (in simulated time an answer takes
    microseconds, and the person hears the action then, not when a busy main thread gets to it); a
    paced answer waits in ``due`` for the main thread to send it when its talk is over."""
    settings = config.participant
    catalogue = load_catalogue(config.catalogue)
    cores = {
        robot: ParticipantCore(robot, catalogue, person_seed(settings.seed, index), settings.person)
        for index, robot in enumerate(served_robots(config))
    }
    answered: dict[str, dict[int, ParticipantResponse]] = {
        robot: {} for robot in cores
    }  # for sensors that missed the push
    due: list[tuple[float, int, ParticipantResponse]] = []  # paced answers, soonest first
    order = itertools.count()
    # guards ``due`` and the cores, and an answer under way (the session must not close under it);
    # notified when an answer is due sooner
    sooner = threading.Condition()
    with node_factory("participant", config) as node:

        def recall(robot: str, parameters: Parameters) -> ParticipantResponse | None:
            step = asked_step(parameters.get("step"))
            if step == PROBE_STEP:  # a presence probe: the person is there, standing as they do
                with sooner:
                    return cores[robot].stance()
            return None if step is None else answered[robot].get(step)

        def send(response: ParticipantResponse) -> None:
            kept = answered[response.robot]
            kept[response.step] = response
            kept.pop(response.step - RECALL_STEPS, None)
            node.put(keys.response(response.robot), response)
            node.stepped(response.robot, response.step)

        def on_command(command: ActionCommand) -> None:
            heard = time.monotonic()
            with sooner:
                if stop.is_set():  # the session is closing: a put now would fail
                    return
                response = cores[command.robot].respond(command)
                if response is None:
                    node.counters.count_stale()
                    return
                if not settings.paced:
                    send(response)
                    return
                heapq.heappush(due, (heard + response.talk_seconds, next(order), response))
                if due[0][2] is response:
                    sooner.notify()

        node.serve_asked(keys.response("*"), recall)
        node.subscribe(keys.action("*"), ActionCommand, on_command)
        node.publishes(keys.response("*"))
        for robot in cores:
            node.add(robot)
        while not stop.is_set():
            with sooner:
                wait = min(POLL_SECONDS, due[0][0] - time.monotonic()) if due else POLL_SECONDS
                if wait > 0:
                    sooner.wait(wait)
                ready = []
                while due and due[0][0] <= time.monotonic() and not stop.is_set():
                    ready.append(heapq.heappop(due)[2])
            for response in ready:
                send(response)
        with sooner:  # an answer under way is sent before the session closes; none starts after
            return 0


if __name__ == "__main__":
    from services.run import service_main  # python -m services.participant is an entry point, manami run participant's

    end_process(service_main("participant", main))
