"""The learner service of one robot: the interaction cycle (``InteractionCycle``) on the bus (a fleet's is host.py).

After every step the learner state, with the step's record, is saved and the record appended to the
step log (``SessionStore``: durable by default, and whole through a crash at any moment), then the
record is published on ``learner/step`` and one line is printed. A restart on the same data folder
resumes the learner exactly and mends the log.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.messages import ActionCommand, ControlCommand, SenseRequest
from protocol.sensors import SENSORS, SensorTable
from protocol.services import ACTION, CONTROL, STEP, TABLES, sense_key, service, service_table
from protocol.steplog import describe_step
from services.common.config import RobotConfig
from services.learner.settings import LearnerSettings
from services.common.personal_data import marker_warning
from services.common.service import Node, Publisher, ServiceNode, inbox
from services.learner.algorithms import make_learner
from services.learner.cycle import InteractionCycle, Liveliness, Phase, Returns, waiting_to_begin
from services.learner.store import SessionStore

log = logging.getLogger(__name__)

#: the learner's row of the service table (protocol/services.py)
LEARNER = service("learner")


class LearnerConfig(RobotConfig, Protocol):
    """What the learner reads of the configuration (services/config.py's ``Config`` is one)."""

    @property
    def learner(self) -> LearnerSettings: ...


#: put in the inbox by Zenoh's thread when it has finished a step: the main loop commits it
_WAKE = object()

#: seconds to let every service's token come back once the robot is reachable again
RETURN_GRACE = 1.0


def session_store(config: LearnerConfig) -> SessionStore:
    """The learner state and the step log of this configuration."""
    settings = config.learner
    return SessionStore(
        Path(settings.data),
        settings.algorithm,
        durable=settings.durable,
        checkpoint_seconds=settings.checkpoint_seconds,
    )


def subscriptions(robot: str, sensors: SensorTable = SENSORS) -> list[tuple[str, type]]:
    """What the learner hears of a step, from its row of the service table (protocol/services.py): each
    sensor's reading key and type, each actuator's done key (not the operator's controls: they are
    subscribed apart, and wait for room in the inbox)."""
    learner = LEARNER if sensors is SENSORS else service("learner", service_table(sensors))
    return [(keys.at(robot, f.key), f.message) for f in learner.subscribes if f.key != CONTROL and f.message]


def main(
    config: LearnerConfig, stop: threading.Event, node_factory: Callable[[str, LearnerConfig], Node] = ServiceNode
) -> int:
    """``node_factory``: the node the learner runs on (a ``FakeNode`` in tests, services/common/fake_node.py)."""
    settings, robot = config.learner, config.robot
    catalogue = load_catalogue(config.catalogue)
    store = session_store(config)
    state_path, log_path = store.checkpointer.path, store.log_path
    learner, restored = store.open(
        make_learner(settings.algorithm, catalogue=catalogue, params=settings.params, seed=settings.seed),
        resume=settings.resume,
    )
    if restored:
        log.info("resumed %s learner at step %d from %s", learner.algorithm, learner.step, state_path)
    events: queue.Queue[Any] = inbox()
    with store, node_factory("learner", config) as node:
        # the learner's row of the service table: the action, each sensor's sense request, the record
        publishers: dict[str, Publisher] = {f.key: node.publisher(keys.at(robot, f.key)) for f in LEARNER.publishes}
        returns = Returns()
        # what the console shows, answered to a get at any time: the tables of the last step committed
        # (of the checkpoint, when it resumed), so a console opened late needs no replay of the session
        shown = [learner.shown(robot)]
        node.serve(keys.tables(robot), lambda parameters: shown[0])

        def on_change(service: str, up: bool) -> None:
            returns.observe(service, up)
            events.put(Liveliness(service, up), timeout=5.0)

        alive = node.watch_alive(on_change)
        cycle = InteractionCycle.from_settings(learner, robot, settings, alive)
        cycle_lock = threading.Lock()  # the cycle is fed on two threads: Zenoh's and this one
        halted = threading.Event()  # stopped (mid-step, or the session ends): Zenoh's thread must not go on

        def on_step_event(event: Any) -> None:
            """A reading or a done report, on Zenoh's thread. Mid-step it is handled right here: the next
            sense request goes out at once and a step it settles is committed here, and the next one
            begun when nothing stands in its way (a hand-over to the main thread costs more than the
            rest of the turn, and much more when the CPUs are busy). Otherwise, and between steps
            (early or stale events), the main thread takes over, as for every other event."""
            with cycle_lock:
                # once stopped, a step under way is no step: the services it waits on may be ending
                # too, and their silence is not the person's answer (the main loop drops it)
                if cycle.phase in (Phase.ACTING, Phase.SENSING) and not halted.is_set() and not stop.is_set():
                    publish(cycle.handle(event, time.monotonic()))
                    if cycle.finished is not None:  # the step settled
                        finish_step()
                        if may_go_on() and cycle.wait_if_away() is None:
                            publish(cycle.begin(time.monotonic()))
                            store.save_due()  # the checkpoint once the next step is under way
                            return
                    if cycle.phase not in (Phase.ACTING, Phase.SENSING):
                        with contextlib.suppress(queue.Full):  # a flood: the main thread looks again within 0.2 s
                            events.put_nowait(_WAKE)
                    return
            events.put_nowait(event)

        for key, kind in subscriptions(robot):
            node.subscribe(key, kind, on_step_event)
        # a liveliness change or an operator's control must not be lost to a flood of readings: it
        # waits for room
        node.subscribe(keys.control(robot), ControlCommand, lambda command: events.put(command, timeout=5.0))
        degraded = 0
        node.announce()
        missing = alive.wait_for(settings.wait_for, settings.startup_timeout, stop)
        if missing:
            log.warning(
                "starting without %s (no liveliness token after %g s)", sorted(missing), settings.startup_timeout
            )

        def publish(messages: list[Any]) -> None:
            """The cycle's requests and commands; its step record is committed by the main loop."""
            for message in messages:
                if isinstance(message, SenseRequest):
                    publishers[sense_key(message.sensor)].put(message)
                elif isinstance(message, ActionCommand):
                    publishers[ACTION].put(message)

        node.core_stale = lambda: cycle.stale
        node.core_details = lambda: {"algorithm": learner.algorithm, "degraded": degraded, "restarts": returns.count}
        started, done, committed = time.monotonic(), 0, 0

        def out_of_time() -> bool:
            return bool(settings.duration) and time.monotonic() - started >= settings.duration

        def may_go_on() -> bool:
            """Whether the next step may begin at once (the main loop's checks, but for the robot away)."""
            if stop.is_set() or halted.is_set() or not cycle.may_begin or settings.step_interval:
                return False
            return not (settings.steps and done >= settings.steps) and not out_of_time()

        def finish_step() -> None:
            """Commit the step the cycle settled (under ``cycle_lock``): the record is durable before
            anyone hears of it."""
            nonlocal done, degraded, committed
            record = cycle.finished
            assert record is not None and cycle.phase is Phase.DONE
            if committed == record.step:
                return
            store.commit(learner, record, defer=True)  # the state's checkpoint: save_due, after the step
            publishers[STEP].put(record)
            shown[0] = learner.shown(robot)
            publishers[TABLES].put(shown[0])
            committed = record.step
            done += 1
            degraded += record.degraded
            node.last_step = record.step
            if not settings.quiet:
                print(describe_step(record, catalogue.categories), flush=True)

        def say(line: str) -> None:
            log.info("%s", line)
            if not settings.quiet:
                print(line, flush=True)

        def feed(timeout: float) -> bool:
            """Hand the cycle the next event (if one comes within ``timeout``); False: none came."""
            try:
                event = events.get(timeout=max(timeout, 0.0))
            except queue.Empty:
                return False
            if event is _WAKE:
                return True
            with cycle_lock:
                if stop.is_set() and cycle.phase in (Phase.ACTING, Phase.SENSING):
                    return True  # stopped mid-step: the loop drops the step (a service ending is no answer)
                # between steps (DONE: the last one settled and learned, paused, the robot away) no step
                # is under way: step learner.step + 1 has not begun
                under_way = cycle.phase in (Phase.ACTING, Phase.SENSING)
                publish(cycle.handle(event, time.monotonic()))
            if isinstance(event, ControlCommand):
                say(
                    f"control: {event.command}{' ' + repr(event.note) if event.note else ''}"
                    f" from {event.source or 'an operator'} {'during' if under_way else 'before'} step {learner.step + 1}"
                )
                warning = marker_warning(event.note) if event.command == "marker" else None
                if warning is not None:
                    say(f"warning: {warning}")
            return True

        waiting = waiting_to_begin(alive, settings.begin_with)
        if waiting is not None:
            say(f"{waiting} (the session begins when it connects)")
            while waiting is not None and not stop.is_set() and not cycle.stopping:
                feed(0.2)
                waiting = waiting_to_begin(alive, settings.begin_with)
            if waiting is None:
                alive.wait_for(settings.wait_for, RETURN_GRACE, stop)
                say(
                    "the avatar page is open; the session begins"
                    if keys.AVATAR in settings.begin_with
                    else "the session begins"
                )
            started = time.monotonic()  # --duration counts from the session's beginning
        while not stop.is_set() and not cycle.stopping:
            if settings.steps and done >= settings.steps:
                break
            if out_of_time():
                break
            if not cycle.may_begin:
                say(f"paused before step {learner.step + 1}; waiting for resume (or stop)")
                while cycle.paused and not cycle.stopping and not stop.is_set() and not out_of_time():
                    feed(0.2)
                if cycle.may_begin:
                    say(f"resumed; going on with step {learner.step + 1}")
                continue
            with cycle_lock:
                away = cycle.wait_if_away()
            if away is not None:
                log.warning("waiting before step %d: %s", learner.step + 1, away)
                waited = time.monotonic()
                while cycle.phase is Phase.AWAY and cycle.may_begin and not stop.is_set() and not out_of_time():
                    due = cycle.deadline  # nobody there: when the next presence probe is due
                    feed(0.2 if due is None else min(0.2, due - time.monotonic()))  # late ones: stale
                    with cycle_lock:  # AWAY: looks again whether the robot is back (nobody there: probes)
                        publish(cycle.expire(time.monotonic()))
                if cycle.phase is Phase.AWAY:
                    continue  # stopped, paused or out of time: the loop's checks say what next
                alive.wait_for(settings.wait_for, RETURN_GRACE, stop)  # the other tokens follow within ms
                if cycle.back_with is not None:
                    log.info(
                        "someone is there again (%s) after %.2f s; going on with step %d",
                        cycle.back_with,
                        time.monotonic() - waited,
                        learner.step + 1,
                    )
                    cycle.back_with = None
                else:
                    log.info(
                        "the robot is back after %.2f s; going on with step %d",
                        time.monotonic() - waited,
                        learner.step + 1,
                    )
            with cycle_lock:
                publish(cycle.begin(time.monotonic()))
            while True:  # until the step is over; Zenoh's thread may take it, and those after it, meanwhile
                with cycle_lock:
                    phase = cycle.phase
                    if phase in (Phase.ACTING, Phase.SENSING) and stop.is_set():
                        halted.set()  # stopped mid-step
                        break
                    if phase not in (Phase.ACTING, Phase.SENSING):
                        if phase is Phase.DONE:
                            finish_step()  # unless Zenoh's thread did
                        break
                    deadline = cycle.deadline
                assert deadline is not None
                if not feed(min(deadline - time.monotonic(), 0.2)):
                    with cycle_lock:
                        publish(cycle.expire(time.monotonic()))
            if phase is Phase.IDLE and not stop.is_set():
                log.warning("the robot went away during step %d; it will be taken again", cycle.step)
                continue
            if phase is Phase.AWAY:
                continue  # Zenoh's thread finished a step and found the robot away: the loop waits for it
            if phase is not Phase.DONE:
                log.warning(
                    "stopped during step %d: it is not learned nor logged (its answers were not all in)", cycle.step
                )
                break  # stopped mid-step: nothing of it was learned or saved
            with cycle_lock:
                store.save_due()
            if settings.step_interval and stop.wait(settings.step_interval):
                break
        with cycle_lock:
            halted.set()  # from here on Zenoh's thread hands everything to the inbox, publishing nothing
        if cycle.stopping:
            say(f"stopped by the operator after step {learner.step}; everything is saved")
        if cycle.pending_markers:
            log.warning(
                "markers heard after the last step, in no record: %s", [(m.time, m.note) for m in cycle.pending_markers]
            )
    log.info(
        "learner stopped after %d steps this run (step %d); log %s, state %s", done, learner.step, log_path, state_path
    )
    return 0
