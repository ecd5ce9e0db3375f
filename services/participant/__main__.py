"""``python -m services.participant`` (or ``manami run participant``): the simulated person.

The single source of truth for the person on a machine without one: the simulated back-ends of
audio, range and vision read its responses from the bus. By default it answers in simulated time
(a 9 s talk is reported at once); ``participant.paced`` (``manami up --paced``) makes it answer after
talking that long, like a person.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading

import zenoh

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.messages import ActionCommand, ParticipantResponse
from services.common.config import Config
from services.common.service import ServiceNode, drain, inbox, service_main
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


def main(config: Config, stop: threading.Event) -> int:
    robot, settings = config.robot, config.participant
    core = ParticipantCore(robot, load_catalogue(config.catalogue), settings.seed, settings.person)
    with ServiceNode("participant", config) as node:
        commands: queue.Queue[ActionCommand] = inbox()
        publisher = node.publisher(keys.response(robot))
        node.subscribe(keys.action(robot), ActionCommand, commands.put_nowait)
        answered: dict[int, ParticipantResponse] = {}  # recent responses, for sensors that missed the push

        def recall(parameters: zenoh.Parameters) -> ParticipantResponse | None:
            step = asked_step(parameters.get("step"))
            return None if step is None else answered.get(step)

        node.serve(keys.response(robot), recall)
        node.announce()
        for command in drain(commands, stop):
            response = core.respond(command)
            if response is None:
                node.counters.count_stale()
                continue
            if settings.paced and stop.wait(response.talk_seconds):
                break
            answered[response.step] = response
            answered.pop(response.step - RECALL_STEPS, None)
            publisher.put(response)
            node.last_step = command.step
    return 0


if __name__ == "__main__":
    sys.exit(service_main("participant", main))
