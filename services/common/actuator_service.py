"""The shape every actuator service shares: an action command in, a done report out.

``ActuatorCore`` is pure (no bus): ``handle(ActionCommand) -> ActuatorDone``; the process around it
(``run_actuator_service``) performs on its main thread, since a dance takes seconds.

Safety, for a core that has a safe state (motion: the arms at rest): the process makes it safe when
it stops (SIGTERM, SIGINT), when the learner's liveliness token goes, ``idle_rest`` seconds after
the last command (the setting of the service, 0: never), and when an operator's control asks for it
(``ActuatorCore.on_control``: motion rests on ``rest`` and ``stop``); an action still going is cut
short first.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import msgspec

from protocol import keys
from protocol.bus import AliveServices
from protocol.messages import ActionCommand, ActuatorDone, ControlCommand
from services.common.config import Config
from services.common.service import POLL_SECONDS, ServiceNode, inbox, make_backend

log = logging.getLogger(__name__)


class ActuatorCore:
    service: ClassVar[str]
    #: the key the core reports its device's state on (published, and answered to gets), if any
    report_key: ClassVar[Callable[[str], str] | None] = None

    def __init__(self, robot: str, backend: Any) -> None:
        self.robot = robot
        self.backend = backend
        self.failed = 0
        self.stale = 0
        self.last_step = 0
        self._cut_short = ""  # why the action in progress was interrupted, if it was

    def perform(self, command: ActionCommand) -> None:
        raise NotImplementedError

    def handle(self, command: ActionCommand) -> ActuatorDone:
        self.last_step = command.step
        self._cut_short = ""
        try:
            self.perform(command)
            if self._cut_short:
                raise RuntimeError(f"{self.service}: step {command.step} cut short: {self._cut_short}")
        except Exception as exc:  # a failing device (or a refused pose) fails this action, not the service
            self.failed += 1
            log.warning("%s: step %d failed: %s", self.service, command.step, exc)
            return ActuatorDone(robot=self.robot, step=command.step, service=self.service, ok=False, error=str(exc))
        return ActuatorDone(robot=self.robot, step=command.step, service=self.service)

    def interrupt(self, reason: str) -> None:
        """Cut the action in progress short (from any thread); the back-end's ``stop``, if it has one."""
        stop = getattr(self.backend, "stop", None)
        if stop is not None:
            self._cut_short = reason
            stop()

    def on_control(self, command: ControlCommand) -> str | None:
        """Why an operator's control makes the device safe now (the action in progress cut short),
        or ``None`` when this device has nothing to do for it."""
        return None

    def make_safe(self, reason: str) -> None:
        """Put the device in its safe state (main thread; nothing for a device that has none)."""

    def report(self, reason: str) -> Any | None:
        """The device's state as a message for ``report_key``, or ``None``."""
        return None

    def latest(self, commands: list[ActionCommand]) -> ActionCommand:
        """Of commands queued together, the newest: the learner has given up on the older ones."""
        self.stale += len(commands) - 1
        return commands[-1]


class SafetyEvent(msgspec.Struct, frozen=True):
    """Make the device safe now: the learner went away, or no command came for ``idle_rest`` s."""

    reason: str


def run_actuator_service(
    config: Config, stop: threading.Event, core_class: type[ActuatorCore], registry: Mapping[str, str]
) -> int:
    name, robot = core_class.service, config.robot
    idle_rest = float(getattr(config.service(name), "idle_rest", 0.0))
    with make_backend(name, config, registry) as backend, ServiceNode(name, config) as node:
        core = core_class(robot, backend)
        node.core_stale = lambda: core.stale
        node.core_failed = lambda: core.failed
        commands: queue.Queue[ActionCommand | SafetyEvent] = inbox()
        publisher = node.publisher(keys.done(robot, name))
        reports = None
        if core_class.report_key is not None:
            reports = node.publisher(core_class.report_key(robot))
            node.serve(core_class.report_key(robot), lambda parameters: core.report("query"))

        def settle(reason: str) -> None:
            if reason != "done":  # after an action the core has already made it safe
                core.make_safe(reason)
            message = core.report(reason)
            if message is not None and reports is not None:
                reports.put(message)

        def safety(reason: str) -> None:  # from Zenoh's or the watchdog's thread
            log.info("%s: %s: making safe", name, reason)
            core.interrupt(reason)
            try:
                commands.put(SafetyEvent(reason), timeout=1.0)
            except queue.Full:
                log.warning("%s: inbox full; %s handled after the queued commands", name, reason)

        def on_liveliness(service: str, up: bool) -> None:
            if service == "learner" and not up:
                safety("learner lost")

        def on_control(command: ControlCommand) -> None:
            reason = core.on_control(command)
            if reason is not None:
                safety(reason)

        node.subscribe(keys.action(robot), ActionCommand, commands.put_nowait)
        node.subscribe(keys.control(robot), ControlCommand, on_control)
        AliveServices(node.session, robot, on_change=on_liveliness)
        last_command = [time.monotonic()]
        idle = threading.Event()  # set once the idle rest was made, cleared by the next command

        def watchdog() -> None:
            while not stop.wait(POLL_SECONDS):
                if idle_rest and not idle.is_set() and time.monotonic() - last_command[0] >= idle_rest:
                    idle.set()
                    safety(f"no action command for {idle_rest:g} s")
            core.interrupt("the service is stopping")

        watcher = threading.Thread(target=watchdog, name=f"{name}-safety", daemon=True)
        watcher.start()
        node.announce()
        while not stop.is_set():
            try:
                first = commands.get(timeout=POLL_SECONDS)
            except queue.Empty:
                continue
            batch = [first]
            while True:
                try:
                    batch.append(commands.get_nowait())
                except queue.Empty:
                    break
            # a command that came before the learner was lost (or the idle time passed) is not performed
            last_safety = max((i for i, item in enumerate(batch) if isinstance(item, SafetyEvent)), default=-1)
            for event in (item for item in batch if isinstance(item, SafetyEvent)):
                settle(event.reason)
            core.stale += sum(isinstance(item, ActionCommand) for item in batch[: last_safety + 1])
            queued = [item for item in batch[last_safety + 1:] if isinstance(item, ActionCommand)]
            if not queued or stop.is_set():
                continue
            command = core.latest(queued)
            last_command[0] = time.monotonic()
            idle.clear()
            done = core.handle(command)
            publisher.put(done)
            node.last_step = command.step
            settle("done")
        settle("stopping")
        watcher.join(timeout=2 * POLL_SECONDS)
    return 0

