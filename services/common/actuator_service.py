"""The shape every actuator service shares: an action command in, a done report out.

``ActuatorCore`` is pure (no bus): ``handle(ActionCommand) -> ActuatorDone``. ``ActuatorLoop``, pure as
well, is the process's policy: of what came in together, which safety events to settle and which
command to perform (the newest after the last safety event), and when the idle rest is due. The
process around them (``run_actuator_service``) only moves messages, and performs on its main thread,
since a dance takes seconds.

Safety, for a core that has a safe state (motion: the arms at rest): the process makes it safe when
it stops (SIGTERM, SIGINT), when the learner's liveliness token goes, ``idle_rest`` seconds after
the last command (the setting of the service, 0: never), and when an operator's control asks for it
(``ActuatorCore.on_control``: motion rests on ``rest`` and ``stop``); an action still going is cut
short first.

A single robot is a fleet of one: the same loop serves ``config.robot``, or with ``robots`` set
every robot in it with the simulated back-end; a simulated fleet has no safe state to keep; a
command is performed where it arrives (on Zenoh's thread) when the simulated action takes no time,
else one robot's after another's on the main thread.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import msgspec

from protocol import keys
from protocol.catalogue import Action, Catalogue, load_catalogue
from protocol.messages import ActionCommand, Actuator, ActuatorDone, ControlCommand
from services.common.backends import BackendError, chosen_backend_name
from services.common.config import RobotConfig
from services.common.fleet_node import robots_node, served_robots
from services.common.service import INBOX_SIZE, POLL_SECONDS, Node, backend_counters, inbox, open_backend

log = logging.getLogger(__name__)

#: refused commands are logged at most once every this many seconds (each is counted)
REFUSAL_LOG_SECONDS = 10.0


class ActionRefused(ValueError):
    """A command whose action id is not in the robot's own catalogue: nothing of it is performed."""


class ActuatorCore:
    """Performs the robot's own catalogue actions, by id: the words said and the motion made are the
    catalogue's entry for the command's action id, never the command's (whoever can put on the bus
    could put words in the robot's mouth otherwise). A learner whose catalogue has other words for
    the same ids (another language) is obeyed with the robot's words; that difference is logged
    once an action. An id the catalogue lacks is refused: not performed, counted in ``failed`` (the
    status's), logged (at most once every ``REFUSAL_LOG_SECONDS``, with how many more since), and
    reported done with ``ok`` false."""

    service: ClassVar[Actuator]
    #: the key the core reports its device's state on (published, and answered to gets), if any
    report_key: ClassVar[Callable[[str], str] | None] = None

    def __init__(self, robot: str, backend: Any, catalogue: Catalogue | None = None) -> None:
        """``catalogue``: the robot's own (``None``: the default one, ``$MANAMI_CATALOGUE``)."""
        self.robot = robot
        self.backend = backend
        self.catalogue = catalogue if catalogue is not None else load_catalogue()
        self.failed = 0
        self.refused = 0  # of ``failed``: commands whose action is not in the catalogue
        self.stale = 0
        self.last_step = 0
        self._cut_short = ""  # why the action in progress was interrupted, if it was
        self._refusal_logged = -math.inf
        self._refusals_unlogged = 0
        self._differences_logged: set[str] = set()  # ids, so at most one line an action of the catalogue

    def perform(self, action: Action) -> None:
        """Perform ``action``, the catalogue's own entry."""
        raise NotImplementedError

    def knows(self, command: ActionCommand) -> bool:
        """Whether the command's action id is in the robot's catalogue (else it is refused)."""
        return command.action.id in self.catalogue.index_of

    def own_action(self, command: ActionCommand) -> Action:
        """The robot's catalogue entry for the command's action id; ``ActionRefused`` if it has none."""
        wanted = command.action
        index = self.catalogue.index_of.get(wanted.id)
        if index is None:
            raise ActionRefused(
                f"{self.service}: action {wanted.id!r} is not in the robot's catalogue ({self.catalogue.source});"
                " refused, nothing performed"
            )
        own = self.catalogue.actions[index]
        if own != wanted and own.id not in self._differences_logged:
            self._differences_logged.add(own.id)
            differ = [f for f in ("category", "words", "motion") if getattr(own, f) != getattr(wanted, f)]
            log.warning(
                "%s: action %r: the command's %s differ from the robot's catalogue (%s); the catalogue's are"
                " performed (logged once an action)",
                self.service,
                own.id,
                " and ".join(differ),
                self.catalogue.source,
            )
        return own

    def handle(self, command: ActionCommand) -> ActuatorDone:
        self.last_step = command.step
        self._cut_short = ""
        try:
            self.perform(self.own_action(command))
            if self._cut_short:
                raise RuntimeError(f"{self.service}: step {command.step} cut short: {self._cut_short}")
        except ActionRefused as exc:
            self.failed += 1
            self.refused += 1
            self._log_refusal(command.step, str(exc))
            return ActuatorDone(robot=self.robot, step=command.step, service=self.service, ok=False, error=str(exc))
        except Exception as exc:  # a failing device (or a refused pose) fails this action, not the service
            self.failed += 1
            log.warning("%s: step %d failed: %s", self.service, command.step, exc)
            return ActuatorDone(robot=self.robot, step=command.step, service=self.service, ok=False, error=str(exc))
        return ActuatorDone(robot=self.robot, step=command.step, service=self.service)

    def _log_refusal(self, step: int, why: str) -> None:
        """Every refusal is counted; a flood of them is a line every ``REFUSAL_LOG_SECONDS``, not one each."""
        now = time.monotonic()
        if now - self._refusal_logged < REFUSAL_LOG_SECONDS:
            self._refusals_unlogged += 1
            return
        more = f" (and {self._refusals_unlogged} more refused since the last line)" if self._refusals_unlogged else ""
        log.warning("%s: step %d: %s%s", self.service, step, why, more)
        self._refusal_logged, self._refusals_unlogged = now, 0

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


class ActuatorLoop:
    """What an actuator process does with what it received, without the bus: ``take`` a batch (the
    items queued together), get the messages to publish (done reports, the core's device reports).

    ``idle_rest``: seconds after the last command the device is made safe (0: never); ``idle_due``
    tells the watchdog when, once per quiet spell.
    """

    def __init__(self, core: ActuatorCore, idle_rest: float, now: float) -> None:
        self.core = core
        self.idle_rest = idle_rest
        self.last_command = now
        self.idle_rested = False  # the idle rest was made; cleared by the next command

    def settle(self, reason: str) -> list[Any]:
        """Make safe (unless after an action: the core has done it) and the device's report, if any."""
        if reason != "done":
            self.core.make_safe(reason)
        message = self.core.report(reason)
        return [] if message is None else [message]

    def take(self, batch: list[ActionCommand | SafetyEvent], now: float, stopping: bool = False) -> list[Any]:
        """Settle each safety event; perform the newest command after the last one (unless ``stopping``).

        A command that came before the learner was lost (or the idle time passed) is not performed:
        it counts as stale, as the older commands queued with the newest one do. One whose action the
        catalogue lacks is refused (a done report with ``ok`` false each), whatever came with it.
        """
        out: list[Any] = []
        last_safety = max((i for i, item in enumerate(batch) if isinstance(item, SafetyEvent)), default=-1)
        for event in batch:
            if isinstance(event, SafetyEvent):
                out += self.settle(event.reason)
        self.core.stale += sum(isinstance(item, ActionCommand) for item in batch[: last_safety + 1])
        queued = [item for item in batch[last_safety + 1 :] if isinstance(item, ActionCommand)]
        # a command the catalogue lacks is refused on its own: queued after the learner's, it must not
        # make the learner's stale (a stranger's command would otherwise silence the robot's)
        for refused in [c for c in queued if not self.core.knows(c)]:
            out.append(self.core.handle(refused))
        queued = [c for c in queued if self.core.knows(c)]
        if not queued or stopping:
            return out
        command = self.core.latest(queued)
        self.last_command = now
        self.idle_rested = False
        out.append(self.core.handle(command))
        return out + self.settle("done")

    def idle_due(self, now: float) -> bool:
        """Whether the idle rest is due now; once due, not again until the next command."""
        if self.idle_rest and not self.idle_rested and now - self.last_command >= self.idle_rest:
            self.idle_rested = True
            return True
        return False


def run_actuator_service(
    config: RobotConfig,
    stop: threading.Event,
    core_class: type[ActuatorCore],
    registry: Mapping[str, str],
    node_factory: Callable[[str, RobotConfig], Node] = robots_node,
) -> int:
    """The actuator of each robot served (``served_robots``: ``config.robot``, or each of ``config.robots``),
    from one node (``node_factory``: a ``FakeNode`` in tests, services/common/fake_node.py).

    Each robot has its own back-end, core and ``ActuatorLoop``. A back-end that performs in
    microseconds (the simulated one with no duration) is driven where its command arrives, on Zenoh's
    thread: the hand-over to the main thread would cost more than the action; any other performs on
    the main thread, one robot's after another's. A device serves one robot: several robots are served
    with the simulated back-end only. The device's safe state (``keeps_safe_state``) is kept when one
    robot is served; a fleet's simulated devices keep none (no controls, no pose; protocol/services.py).
    """
    name = core_class.service
    robots = served_robots(config)
    if len(robots) > 1 and chosen_backend_name(name, config.service(name).backend, "simulated") != "simulated":
        raise BackendError(
            f"robots: {name} serves several robots only with its simulated back-end (a device serves one robot)"
        )
    keeps_safe_state = len(robots) == 1
    idle_rest = float(getattr(config.service(name), "idle_rest", 0.0)) if keeps_safe_state else 0.0
    with contextlib.ExitStack() as stack:
        backends = {
            robot: stack.enter_context(open_backend(name, config, registry, bus=config.bus, robot=robot))
            for robot in robots
        }
        node = stack.enter_context(node_factory(name, config))
        catalogue = load_catalogue(config.catalogue)
        cores = {robot: core_class(robot, backend, catalogue) for robot, backend in backends.items()}
        node.more_counters += backend_counters(backends.values())
        started = time.monotonic()
        loops = {robot: ActuatorLoop(core, idle_rest, started) for robot, core in cores.items()}
        locks = {robot: threading.Lock() for robot in robots}  # a robot's loop: Zenoh's thread, the main one
        node.core_stale = lambda robot: cores[robot].stale
        node.details = lambda robot: {"failed": cores[robot].failed}
        commands: queue.Queue[tuple[str, ActionCommand | SafetyEvent]] = inbox(max(INBOX_SIZE, 4 * len(robots)))
        node.publishes(keys.done("*", name))
        report_key = core_class.report_key if keeps_safe_state else None
        if report_key is not None:
            node.publishes(report_key("*"))
            node.serve(report_key("*"), lambda robot: cores[robot].report("query"))

        def publish(robot: str, messages: list[Any]) -> None:
            for message in messages:
                if isinstance(message, ActuatorDone):
                    node.put(keys.done(robot, name), message)
                    node.stepped(robot, message.step)
                elif report_key is not None:
                    node.put(report_key(robot), message)

        def take(robot: str, batch: list[ActionCommand | SafetyEvent]) -> None:
            with locks[robot]:
                publish(robot, loops[robot].take(batch, time.monotonic(), stopping=stop.is_set()))

        def safety(robot: str, reason: str) -> None:  # from Zenoh's or the watchdog's thread
            log.info("%s: %s: making safe", name, reason)
            cores[robot].interrupt(reason)
            try:
                commands.put((robot, SafetyEvent(reason)), timeout=1.0)
            except queue.Full:
                log.warning("%s: inbox full; %s handled after the queued commands", name, reason)

        def on_liveliness(robot: str, service: str, up: bool) -> None:
            if service == "learner" and not up:
                safety(robot, "learner lost")

        def on_control(command: ControlCommand) -> None:
            reason = cores[command.robot].on_control(command)
            if reason is not None:
                safety(command.robot, reason)

        instant = all(getattr(backend, "instant", False) for backend in backends.values())

        def on_command(command: ActionCommand) -> None:
            if instant:
                take(command.robot, [command])
            else:
                commands.put_nowait((command.robot, command))

        node.subscribe(keys.action("*"), ActionCommand, on_command)
        if keeps_safe_state:
            node.subscribe(keys.control("*"), ControlCommand, on_control)
            for robot in robots:
                node.watch_services(robot, functools.partial(on_liveliness, robot))

        def watchdog() -> None:
            while not stop.wait(POLL_SECONDS):
                for robot, loop in loops.items() if idle_rest else ():
                    if loop.idle_due(time.monotonic()):
                        safety(robot, f"no action command for {idle_rest:g} s")
            for core in cores.values():
                core.interrupt("the service is stopping")

        watcher = threading.Thread(target=watchdog, name=f"{name}-safety", daemon=True)
        watcher.start()
        for robot in robots:
            node.add(robot)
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
            for robot in dict.fromkeys(robot for robot, _ in batch):  # one robot's after another's, in order
                take(robot, [item for each, item in batch if each == robot])
        if keeps_safe_state:
            for robot, loop in loops.items():
                with locks[robot]:
                    publish(robot, loop.settle("stopping"))
        watcher.join(timeout=2 * POLL_SECONDS)
    return 0
