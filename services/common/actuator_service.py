"""The shape every actuator service shares: an action command in, a done report out.

``ActuatorCore`` is pure (no bus): ``handle(ActionCommand) -> ActuatorDone``; the process around it
(``run_actuator_service``) performs on its main thread, since a dance takes seconds.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Mapping
from typing import Any, ClassVar

from protocol import keys
from protocol.messages import ActionCommand, ActuatorDone
from services.common.config import Config
from services.common.service import ServiceNode, drain, make_backend

log = logging.getLogger(__name__)


class ActuatorCore:
    service: ClassVar[str]

    def __init__(self, robot: str, backend: Any) -> None:
        self.robot = robot
        self.backend = backend

    def perform(self, command: ActionCommand) -> None:
        raise NotImplementedError

    def handle(self, command: ActionCommand) -> ActuatorDone:
        try:
            self.perform(command)
        except Exception as exc:  # a failing device fails this action, not the service
            log.warning("%s: step %d failed: %s", self.service, command.step, exc)
            return ActuatorDone(robot=self.robot, step=command.step, service=self.service, ok=False, error=str(exc))
        return ActuatorDone(robot=self.robot, step=command.step, service=self.service)


def run_actuator_service(
    config: Config, stop: threading.Event, core_class: type[ActuatorCore], registry: Mapping[str, str]
) -> int:
    name, robot = core_class.service, config.robot
    with make_backend(name, config, registry) as backend, ServiceNode(name, config) as node:
        core = core_class(robot, backend)
        commands: queue.SimpleQueue[ActionCommand] = queue.SimpleQueue()
        publisher = node.publisher(keys.done(robot, name))
        node.subscribe(keys.action(robot), ActionCommand, commands.put)
        node.announce()
        for command in drain(commands, stop):
            publisher.put(core.handle(command))
            node.last_step = command.step
    return 0
