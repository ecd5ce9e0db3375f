"""``python -m services.participant`` (or ``manami run participant``): the simulated person.

The single source of truth for the person on a machine without one: the simulated back-ends of
audio, range and vision read its responses from the bus. By default it answers in simulated time
(a 9 s talk is reported at once); ``participant.paced`` (``manami up --paced``) makes it answer after
talking that long, like a person. With ``robots`` set one process is the person of every robot
(``serve_fleet``), each with a seed of its own; paced answers are kept in a queue by the time they
are due, so one person's long talk never holds up another's answer.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import queue
import threading
import time

import zenoh

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.codec import encode
from protocol.messages import PROBE_STEP, ActionCommand, ParticipantResponse
from services.participant.settings import ParticipantConfig
from services.common.fleet_node import FleetNode, any_robot
from services.common.service import POLL_SECONDS, ServiceNode, drain, end_process, inbox, wait_for_stop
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


def main(config: ParticipantConfig, stop: threading.Event) -> int:
    if config.robots:
        return serve_fleet(config, stop)
    robot, settings = config.robot, config.participant
    core = ParticipantCore(robot, load_catalogue(config.catalogue), settings.seed, settings.person)
    with ServiceNode("participant", config) as node:
        commands: queue.Queue[ActionCommand] = inbox()
        publisher = node.publisher(keys.response(robot))
        answered: dict[int, ParticipantResponse] = {}  # recent responses, for sensors that missed the push

        def recall(parameters: zenoh.Parameters) -> ParticipantResponse | None:
            step = asked_step(parameters.get("step"))
            if step == PROBE_STEP:  # a presence probe: the person is there, standing as they do
                with respond_lock:
                    return core.stance()
            return None if step is None else answered.get(step)

        respond_lock = threading.Lock()

        node.serve(keys.response(robot), recall)

        def send(response: ParticipantResponse) -> None:
            answered[response.step] = response
            answered.pop(response.step - RECALL_STEPS, None)
            publisher.put(response)
            node.last_step = response.step

        def answer(command: ActionCommand) -> None:
            with respond_lock:
                if stop.is_set():  # the session is closing: a put now would fail
                    return
                response = core.respond(command)
                if response is None:
                    node.counters.count_stale()
                    return
                send(response)

        if not settings.paced:
            # in simulated time an answer takes microseconds: given on Zenoh's thread, it saves the hand-over
            node.subscribe(keys.action(robot), ActionCommand, answer)
            node.announce()
            wait_for_stop(stop)
            with respond_lock:  # an answer under way is sent before the session closes; none starts after
                return 0
        node.subscribe(keys.action(robot), ActionCommand, commands.put_nowait)
        node.announce()
        for command in drain(commands, stop):
            response = core.respond(command)
            if response is None:
                node.counters.count_stale()
                continue
            if stop.wait(response.talk_seconds):
                break
            send(response)
    return 0


def person_seed(seed: int | None, index: int) -> int | None:
    """The seed of the ``index``-th robot's person: one seed in the config gives each its own person."""
    return None if seed is None else seed + index


def serve_fleet(config: ParticipantConfig, stop: threading.Event) -> int:
    """The person of every robot in ``config.robots``. A command is answered where it arrives, on
    Zenoh's thread (the person hears the action then, not when a busy main thread gets to it); a
    paced answer waits in ``due`` for the main thread to send it when its talk is over."""
    settings = config.participant
    catalogue = load_catalogue(config.catalogue)
    cores = {
        robot: ParticipantCore(robot, catalogue, person_seed(settings.seed, index), settings.person)
        for index, robot in enumerate(config.robots)
    }
    answered: dict[str, dict[int, ParticipantResponse]] = {robot: {} for robot in cores}
    due: list[tuple[float, int, ParticipantResponse]] = []  # paced answers, soonest first
    order = itertools.count()
    sooner = threading.Condition()  # guards ``due`` and the cores; notified when an answer is due sooner
    with FleetNode("participant", config) as node:

        def recall(query: zenoh.Query) -> None:
            robot, step = keys.robot_of_key(str(query.key_expr)), asked_step(query.parameters.get("step"))
            response = None if step is None else answered.get(robot, {}).get(step)
            if step == PROBE_STEP and robot in cores:  # a presence probe: the person is there
                with sooner:
                    response = cores[robot].stance()
            if response is not None:
                query.reply(keys.response(robot), encode(response))

        def send(response: ParticipantResponse) -> None:
            kept = answered[response.robot]
            kept[response.step] = response
            kept.pop(response.step - RECALL_STEPS, None)
            node.put(keys.response(response.robot), response)
            node.last_step[response.robot] = response.step

        def on_command(command: ActionCommand) -> None:
            heard = time.monotonic()
            with sooner:
                response = cores[command.robot].respond(command)
                if response is None:
                    node.counters.count_stale()
                    return
                if settings.paced:
                    heapq.heappush(due, (heard + response.talk_seconds, next(order), response))
                    if due[0][2] is response:
                        sooner.notify()
                    return
            send(response)

        recall_queryable = node.session.declare_queryable(
            any_robot(keys.response("x")), zenoh.handlers.Callback(recall, indirect=False)
        )
        node.subscribe(any_robot(keys.action("x")), ActionCommand, on_command)
        node.publishes(any_robot(keys.response("x")))
        for robot in cores:
            node.add(robot)
        try:
            while not stop.is_set():
                with sooner:
                    wait = min(POLL_SECONDS, due[0][0] - time.monotonic()) if due else POLL_SECONDS
                    if wait > 0:
                        sooner.wait(wait)
                    ready = []
                    while due and due[0][0] <= time.monotonic():
                        ready.append(heapq.heappop(due)[2])
                for response in ready:
                    send(response)
        finally:
            recall_queryable.undeclare()
    return 0


if __name__ == "__main__":
    from services.run import service_main  # python -m services.participant is an entry point, manami run participant's

    end_process(service_main("participant", main))
