"""The learner host: the learners of many robots (or web sessions) in one process.

``manami run learner --robots r1,r2,...`` (or ``learner.discover``: every robot whose services it
sees) runs one ``Session`` per robot: its own ``InteractionCycle``, deadlines, view of its robot's
liveliness tokens, step log and learner state (``<learner.data>/<robot>/``). Sessions are added
and removed while the host runs (``add``/``remove``; with ``discover``, when a robot's services
appear, and ``learner.forget_after`` seconds after the last of them went).

Nothing a session does waits on another. Each session's events are handled under its own lock,
right where they arrive (Zenoh's thread: no hand-over to another thread, which is a step's largest
cost after the bus itself); deadlines and paced starts are kept in one timer heap; a step's record
is committed (the log fsynced) by a small pool of writer threads, after which it is published and the
session's next step begins; the state's checkpoint is written after that, so it is no part of a
step (the log already holds the step, and a crash before the checkpoint replays it). A session
whose handling raises is stopped and counted, the rest go on; a bad payload is dropped and counted
at the bus's edge (``FleetNode``); a robot whose sensors are dead gets its neutral readings at its
own deadlines.

A single robot's learner (services/learner/service.py) is a host of one session (``one_robot``).
A session waits: its first step for every ``learner.wait_for`` service (up to ``learner.startup_timeout``), then for its robot's
``learner.begin_with`` tokens (the avatar page, no time limit; ``learner.duration`` counts from its
beginning); between steps, while its robot is away, in its cycle's AWAY phase (``wait_if_away``),
which the robot's tokens coming back end (each one reaches the cycle as an event, so no polling).
"""

from __future__ import annotations

import functools
import heapq
import itertools
import logging
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import msgspec

from protocol import keys
from protocol.catalogue import Catalogue, load_catalogue
from protocol import services as services_table
from protocol.messages import (
    ROBOT_ID_RULE,
    ActionCommand,
    ControlCommand,
    LearnerTables,
    SenseRequest,
    StepRecord,
    is_robot_id,
)
from protocol.sensors import SENSORS, SensorTable
from protocol.services import CONTROL
from protocol.steplog import describe_step
from services.common.config import RobotConfig, with_bus
from services.common.personal_data import marker_warning
from services.learner.settings import LearnerSettings
from services.common.fleet_node import FleetNode
from services.common.service import Node
from services.learner.algorithms import make_learner
from services.learner.cycle import InteractionCycle, Liveliness, Phase, Returns, waiting_to_begin
from services.learner.store import SessionStore

log = logging.getLogger(__name__)

#: concurrent fsyncs of different files share one journal commit (ext4: 4 threads about 7x one, 32 about 19x)
WRITERS = 16
#: sessions opened at once (their robots' keys are declared one robot at a time: ``FleetNode.add``)
OPENERS = 2
#: the learner's row of the service table (protocol/services.py)
LEARNER = services_table.service("learner")
#: the refused tokens' keys logged, one line each; more are counted only
MAX_REFUSED_LOGGED = 100
#: seconds to let every service's token come back once the robot is reachable again
RETURN_GRACE = 1.0


class LearnerConfig(RobotConfig, Protocol):
    """What the learner reads of the configuration (services/config.py's ``Config`` is one)."""

    @property
    def learner(self) -> LearnerSettings: ...


def subscriptions(robot: str, sensors: SensorTable = SENSORS) -> list[tuple[str, type]]:
    """What the learner hears of a step, from its row of the service table (protocol/services.py): each
    sensor's reading key and type, each actuator's done key (``robot``: ``*`` for every robot's; not
    the operator's controls, subscribed apart)."""
    learner = (
        LEARNER if sensors is SENSORS else services_table.service("learner", services_table.service_table(sensors))
    )
    return [(keys.at(robot, f.key), f.message) for f in learner.subscribes if f.key != CONTROL and f.message]


def session_seed(seed: int | None, robot: str) -> int | None:
    """Each robot's learner draws from its own seed, the same however the host found it."""
    return None if seed is None else seed + zlib.crc32(robot.encode())


@dataclass
class Session:
    """One robot's learner: its cycle, store and liveliness view; touched only under ``lock``."""

    robot: str
    cycle: InteractionCycle
    store: SessionStore
    alive: set[str]
    lock: threading.Lock = field(default_factory=threading.Lock)
    returns: Returns = field(default_factory=Returns)
    opened: float = field(default_factory=time.monotonic)  # learner.startup_timeout counts from it
    started: float = 0.0  # when its first step began: learner.duration counts from it
    steps: int = 0
    degraded: int = 0
    waiting: str = "start"  # "start", "away", "paused", "timer", "commit", "" (mid-step), "done", "failed"
    told: str = ""  # why it waits to begin, once said
    away_since: float = 0.0  # when its cycle went AWAY
    step_began: float = 0.0
    scheduled: float = 0.0  # when the next step is due to begin (with learner.step_interval)
    timer: float | None = None  # the deadline a timer is set for
    #: held while the store is written (a commit runs outside ``lock``, so events are not held up)
    io_lock: threading.Lock = field(default_factory=threading.Lock)
    #: per step: (monotonic at begin, monotonic when its record was committed, the record)
    on_step: Callable[[Session, float, float, StepRecord], None] | None = None
    #: what the console shows: the tables after the last step committed (answered to a get on them)
    shown: LearnerTables | None = None


class LearnerHost:
    """Sessions for many robots on one session of the bus; ``add``/``remove`` any time.

    ``one_robot``: the learner of ``config.robot`` alone (services/learner/service.py), a fleet of one
    as the single-robot learner always was: its robot's concrete keys only, its folder
    ``learner.data`` itself, its seed ``learner.seed``, its lines unprefixed, ``learner.step_interval``
    counted from a step's end, and an operator's stop ends the host. ``stop`` set: no event is
    handled any more and no step begins (a step under way is dropped at ``close``, as a stopped
    learner drops it: the services it waits on may be ending too, and their silence is no answer)."""

    def __init__(
        self,
        config: LearnerConfig,
        node: Node,
        catalogue: Catalogue | None = None,
        on_step: Callable[[Session, float, float, StepRecord], None] | None = None,
        *,
        one_robot: bool = False,
        stop: threading.Event | None = None,
    ) -> None:
        self.config = config
        self.settings: LearnerSettings = config.learner
        self.node = node
        self.one_robot = one_robot
        #: the robot segment of the keys it subscribes to, serves and watches
        self.robot_keys = config.robot if one_robot else "*"
        self.stopped = stop or threading.Event()
        self.catalogue = catalogue or load_catalogue(config.catalogue)
        self.on_step = on_step
        self.sessions: dict[str, Session] = {}
        self.failed: dict[str, str] = {}  # robot -> why its session stopped
        #: robot -> what stopped its session: its folder could not be opened (damaged, foreign, or another
        #: session's), or its handling raised
        self.errors: dict[str, Exception] = {}
        self._opening: set[str] = set()
        #: the tables of a session whose robot is served, until the session is seen (``sessions``)
        self._opened: dict[str, LearnerTables] = {}
        self._lock = threading.Lock()
        self._alive: dict[str, set[str]] = {}  # robot -> services up, kept for robots not served too
        self._gone_since: dict[str, float] = {}
        self.refused_tokens = 0  # liveliness tokens whose robot segment is no robot id
        self._refused_keys: set[str] = set()
        self._timers: list[tuple[float, int, str, str]] = []
        self._timer_order = itertools.count()
        self._timer_cond = threading.Condition()
        self._writers = ThreadPoolExecutor(WRITERS, thread_name_prefix="learner-commit")
        # not the writers: a thousand sessions arriving must not hold up the commits of those already stepping
        self._openers = ThreadPoolExecutor(OPENERS, thread_name_prefix="learner-open")
        self._stop = threading.Event()
        self._timer_thread = threading.Thread(target=self._run_timers, name="learner-timers", daemon=True)
        self._subscribe()
        self._timer_thread.start()

    # --- the bus --------------------------------------------------------------------------------
    def _subscribe(self) -> None:
        node = self.node
        # the learner's row of the service table (protocol/services.py), for its robot or every robot
        for key, kind in subscriptions(self.robot_keys):
            node.subscribe(key, kind, self._on_event)
        node.subscribe(keys.control(self.robot_keys), ControlCommand, self._on_control)
        for flow in LEARNER.publishes:
            node.publishes(keys.at(self.robot_keys, flow.key))
        node.serve(keys.tables(self.robot_keys), self._shown)
        node.watch_tokens(keys.alive_any(self.robot_keys), self._on_token)
        node.details = self._details

    def _publish(self, robot: str, message: Any) -> None:
        if isinstance(message, SenseRequest):
            key = keys.sense(robot, message.sensor)
        elif isinstance(message, ActionCommand):
            key = keys.action(robot)
        else:
            key = keys.step(robot)
        self.node.put(key, message)

    def _shown(self, robot: str) -> LearnerTables | None:
        session = self.sessions.get(robot)
        return self._opened.get(robot) if session is None else session.shown

    def _details(self, robot: str) -> dict[str, Any]:
        session = self.sessions.get(robot)
        if session is None:
            return {}
        return {
            "algorithm": session.cycle.learner.algorithm,
            "degraded": session.degraded,
            "restarts": session.returns.count,
            "stale": session.cycle.stale,
        }

    def _on_token(self, where: str, up: bool) -> None:
        if self._stop.is_set():
            return  # closing: no session is added any more
        robot, service = keys.robot_of_key(where), keys.service_of_key(where)
        if not robot:  # its robot segment is no robot id (manami/../audio/alive): no session, no folder
            self._refuse_token(where)
            return
        if service == "learner":
            return
        with self._lock:
            services = self._alive.setdefault(robot, set())
            (services.add if up else services.discard)(service)
            present = bool(services & set(self.settings.wait_for))
            if present:
                self._gone_since.pop(robot, None)
            else:
                self._gone_since.setdefault(robot, time.monotonic())
            session = self.sessions.get(robot)
        if session is None:
            if up and self.settings.discover and present and robot not in self.failed:
                self.add(robot)
            return
        self._guarded(session, lambda: self._liveliness_changed(session, service, up))

    def _refuse_token(self, key: str) -> None:
        """Count a token whose robot is no robot id; log each such key once (its put and its delete
        are one), and only the first ``MAX_REFUSED_LOGGED`` keys, so a flood of them is no log flood."""
        with self._lock:
            self.refused_tokens += 1
            first = key not in self._refused_keys and len(self._refused_keys) < MAX_REFUSED_LOGGED
            if first:
                self._refused_keys.add(key)
        if first:
            log.warning(
                "refused the liveliness token %r: its robot %r is not a robot id (%s)%s",
                key,
                key.split("/")[1] if "/" in key else key,
                ROBOT_ID_RULE,
                "; further refused tokens are counted, not logged"
                if len(self._refused_keys) == MAX_REFUSED_LOGGED
                else "",
            )

    def _on_control(self, command: ControlCommand) -> None:
        """An operator's pause, resume, stop or marker for one session (the cycle keeps them)."""
        session = self.sessions.get(command.robot)
        if session is not None:
            self._guarded(session, lambda: self._control(session, command))

    def _control(self, session: Session, command: ControlCommand) -> None:
        # between steps (the step interval, a wait for someone) no step is under way yet; nor once
        # the last one settled (DONE: learned, maybe still being committed)
        under_way = session.cycle.phase in (Phase.ACTING, Phase.SENSING)
        self._handle(session, command)
        self._say(
            session,
            f"control: {command.command}{' ' + repr(command.note) if command.note else ''}"
            f" from {command.source or 'an operator'} {'during' if under_way else 'before'}"
            f" step {session.cycle.learner.step + 1}",
        )
        warning = marker_warning(command.note) if command.command == "marker" else None
        if warning is not None:
            self._say(session, f"warning: {warning}")
        if command.command == "resume" and session.waiting == "paused" and session.cycle.may_begin:
            self._say(session, f"resumed; going on with step {session.cycle.learner.step + 1}")
            session.waiting = "timer"
            self._schedule(time.monotonic(), session.robot, "begin")
        elif command.command == "pause" and session.waiting == "away":
            self._begin(session)  # it waits paused now, not for its robot
        elif command.command == "stop" and session.waiting in ("paused", "timer", "away", "start"):
            session.waiting = "done"  # a step under way completes first (its commit then finds the stop)

    def _on_event(self, event: Any) -> None:
        session = self.sessions.get(event.robot)
        if session is not None:
            self._guarded(session, lambda: self._handle(session, event))

    # --- sessions --------------------------------------------------------------------------------
    def add(self, robot: str) -> None:
        """Start serving ``robot``: its folder is opened on an opener thread (a new log's directory is
        fsynced once), so adding a thousand sessions holds up no one's step."""
        if not is_robot_id(robot):  # it names the session's folder under learner.data
            raise ValueError(f"robot {robot!r} is not a robot id ({ROBOT_ID_RULE})")
        with self._lock:
            if robot in self.sessions or robot in self._opening:
                return
            self._opening.add(robot)
        self._openers.submit(self._open, robot)

    def _open(self, robot: str) -> Session | None:
        try:
            return self._open_session(robot)
        finally:
            with self._lock:
                self._opening.discard(robot)

    def _open_session(self, robot: str) -> Session | None:
        settings = self.settings
        store = SessionStore(
            Path(settings.data) if self.one_robot else Path(settings.data) / robot,
            settings.algorithm,
            durable=settings.durable,
            checkpoint_seconds=settings.checkpoint_seconds,
        )
        try:
            learner, restored = store.open(
                make_learner(
                    settings.algorithm,
                    catalogue=self.catalogue,
                    params=settings.params,
                    seed=settings.seed if self.one_robot else session_seed(settings.seed, robot),
                ),
                resume=settings.resume,
            )
        except Exception as exc:  # a damaged or foreign folder, or one in use, stops this session only
            self.failed[robot] = str(exc)
            self.errors[robot] = exc
            log.error("robot %s: cannot open its session: %s", robot, exc)
            return None
        # the robot served before its session is seen: a token event may begin its first step at once,
        # and the answers to that step are dropped as another process's until the node serves the robot.
        # Its tables are answered from its token on: a console that hears the token asks for them once
        shown = self._opened[robot] = learner.shown(robot)
        self.node.add(robot)
        with self._lock:
            alive = set(self._alive.get(robot, ()))
            self._alive[robot] = alive  # the session's view is the host's set for it
            cycle = InteractionCycle.from_settings(learner, robot, settings, alive)
            session = Session(robot, cycle, store, alive, on_step=self.on_step, shown=shown)
            for service in alive:  # up before the session began: a later return is a restart
                session.returns.observe(service, True)
            self.sessions[robot] = session
            self._opened.pop(robot, None)
        if restored:
            log.info(
                "robot %s: resumed its %s learner at step %d from %s",
                robot,
                learner.algorithm,
                learner.step,
                store.checkpointer.path,
            )
        self._schedule(time.monotonic(), robot, "begin")
        return session

    def remove(self, robot: str) -> None:
        """Stop serving ``robot``: a step under way is dropped (as a stopped learner drops it), all saved."""
        with self._lock:
            session = self.sessions.pop(robot, None)
        if session is None:
            return
        with session.lock, session.io_lock:
            session.waiting = "done"
            session.store.close()
        self.node.remove(robot)
        cycle = session.cycle
        if cycle.phase in (Phase.ACTING, Phase.SENSING):
            log.warning(
                "robot %s: stopped during step %d: it is not learned nor logged (its answers were not all in)",
                robot,
                cycle.step,
            )
        if cycle.stopping:
            self._say(session, f"stopped by the operator after step {cycle.learner.step}; everything is saved")
        if cycle.pending_markers:
            log.warning(
                "robot %s: markers heard after the last step, in no record: %s",
                robot,
                [(m.time, m.note) for m in cycle.pending_markers],
            )
        log.info(
            "robot %s: session ended: learner stopped after %d steps this run (step %d); log %s, state %s",
            robot,
            session.steps,
            cycle.learner.step,
            session.store.log_path,
            session.store.checkpointer.path,
        )

    def _guarded(self, session: Session, work: Callable[[], None], *, stopped_too: bool = False) -> None:
        """Run ``work`` under the session's lock; a session whose handling raises is stopped alone.
        Once ``stopped`` is set only the work marked ``stopped_too`` is done (a commit's telling)."""
        try:
            with session.lock:
                if session.waiting in ("done", "failed") or (self.stopped.is_set() and not stopped_too):
                    return
                work()
        except Exception as exc:
            log.exception("robot %s: its session failed and is stopped (the others go on)", session.robot)
            session.waiting = "failed"
            self.failed[session.robot] = repr(exc)
            self.errors[session.robot] = exc
            with self._lock:
                self.sessions.pop(session.robot, None)
            try:
                session.store.close()
            except Exception:  # the state's last save failed as well: the log, closed, holds every step
                log.exception("robot %s: its state could not be saved as its session stopped", session.robot)
            self.node.remove(session.robot)

    # --- one session's step (always under its lock) ---------------------------------------------
    def _emit(self, session: Session, messages: Iterable[Any]) -> None:
        for message in messages:
            if isinstance(message, StepRecord):
                session.waiting = "commit"
                self._writers.submit(self._commit, session, message)
            else:
                self._publish(session.robot, message)
        cycle = session.cycle
        # mid-step a deadline; nobody there (AWAY), when the next presence probe is due
        if cycle.phase in (Phase.ACTING, Phase.SENSING, Phase.AWAY) and cycle.deadline not in (None, session.timer):
            session.timer = cycle.deadline  # one timer a deadline, not one an event
            self._schedule(cycle.deadline, session.robot, "expire")

    def _handle(self, session: Session, event: Any) -> None:
        running = session.cycle.phase in (Phase.ACTING, Phase.SENSING)
        self._emit(session, session.cycle.handle(event, time.monotonic()))
        self._presence_changed(session, running)

    def _presence_changed(self, session: Session, running: bool) -> None:
        """A step that found nobody there puts its session in the cycle's AWAY phase; the probe
        that sees someone again takes it out, and its next step begins."""
        cycle, now = session.cycle, time.monotonic()
        if running and cycle.phase is Phase.AWAY:
            log.warning("robot %s: waiting before step %d: %s", session.robot, cycle.learner.step + 1, cycle.away)
            session.waiting, session.away_since = "away", now
            self._schedule_end(session)
        elif session.waiting == "away" and cycle.phase is not Phase.AWAY and cycle.back_with is not None:
            log.info(
                "robot %s: someone is there again (%s) after %.2f s; going on with step %d",
                session.robot,
                cycle.back_with,
                now - session.away_since,
                cycle.learner.step + 1,
            )
            cycle.back_with = None
            session.waiting = "timer"
            self._begin(session)

    def _liveliness_changed(self, session: Session, service: str, up: bool) -> None:
        session.returns.observe(service, up)
        cycle = session.cycle
        was_running = cycle.phase in (Phase.ACTING, Phase.SENSING)
        self._emit(session, cycle.handle(Liveliness(service, up), time.monotonic()))  # AWAY: back if reachable
        self._presence_changed(session, was_running)  # a sensor gone ended the step: nobody there?
        if was_running and cycle.phase is Phase.IDLE:  # abandoned: the robot went away mid-step
            log.warning(
                "robot %s: the robot went away during step %d; it will be taken again", session.robot, cycle.step
            )
            session.waiting = "away"
            self._begin(session)  # into the AWAY phase (or the same step again, were it back already)
        elif up and (session.waiting == "start" or (session.waiting == "away" and cycle.phase is not Phase.AWAY)):
            # the next step once every expected service is up again, or RETURN_GRACE after the first
            soon = 0.0 if set(self.settings.wait_for) <= session.alive else RETURN_GRACE
            self._schedule(time.monotonic() + soon, session.robot, "begin")

    def _expire(self, session: Session) -> None:
        running = session.cycle.phase in (Phase.ACTING, Phase.SENSING)
        self._emit(session, session.cycle.expire(time.monotonic()))
        self._presence_changed(session, running)

    def _begin(self, session: Session) -> None:
        if session.waiting not in ("start", "away", "timer", "paused") or self.stopped.is_set():
            return
        settings, cycle, now = self.settings, session.cycle, time.monotonic()
        if session.waiting == "timer" and now < session.scheduled:
            return  # a begin timer set before this step was paced (a token's return)
        if session.waiting == "start" and not self._ready_to_start(session, now):
            return
        if (
            settings.steps
            and session.steps >= settings.steps
            or (settings.duration and now - session.started >= settings.duration)
            or cycle.stopping
        ):
            session.waiting = "done"
            return
        if cycle.paused:
            if session.waiting != "paused":
                self._say(session, f"paused before step {cycle.learner.step + 1}; waiting for resume (or stop)")
                self._schedule_end(session)
            session.waiting = "paused"  # a resume brings it back here
            return
        entering = cycle.phase is not Phase.AWAY
        away = cycle.wait_if_away()
        if away is not None:  # the cycle is AWAY: its robot's tokens coming back bring it back here
            if entering:
                log.warning("robot %s: waiting before step %d: %s", session.robot, cycle.learner.step + 1, away)
                session.away_since = now
                self._schedule_end(session)
            session.waiting = "away"
            return
        if session.waiting == "away":
            log.info(
                "robot %s: the robot is back after %.2f s; going on with step %d",
                session.robot,
                now - session.away_since,
                cycle.learner.step + 1,
            )
        session.waiting = ""
        session.step_began = now
        self._emit(session, session.cycle.begin(now))

    def _ready_to_start(self, session: Session, now: float) -> bool:
        """Whether the session may take its first step; if so, it begins now (``learner.duration``
        counts from here). As the single-robot learner: every ``wait_for`` service first, up to
        ``startup_timeout``; then its robot's ``begin_with`` tokens, with no time limit."""
        settings = self.settings
        missing = set(settings.wait_for) - session.alive
        if missing and now - session.opened < settings.startup_timeout:
            # a token brings it back here, or the timeout
            self._schedule(session.opened + settings.startup_timeout, session.robot, "begin")
            return False
        waiting = waiting_to_begin(session.alive, settings.begin_with)
        if waiting is not None:  # its token coming up brings it back here
            if not session.told:
                session.told = waiting
                self._say(session, f"{waiting} (the session begins when it connects)")
            return False
        if session.told:
            self._say(
                session,
                "the avatar page is open; the session begins"
                if keys.AVATAR in settings.begin_with
                else "the session begins",
            )
        if missing:
            log.warning(
                "robot %s: starting without %s (no liveliness token after %g s)",
                session.robot,
                sorted(missing),
                settings.startup_timeout,
            )
        session.started = now
        return True

    def _schedule_end(self, session: Session) -> None:
        """A session that waits (paused, its robot away) ends at its ``learner.duration`` all the same:
        a begin then, which finds it out of time."""
        if self.settings.duration:
            self._schedule(session.started + self.settings.duration, session.robot, "begin")

    def _say(self, session: Session, line: str) -> None:
        log.info("robot %s: %s", session.robot, line)
        if not self.settings.quiet:
            print(line if self.one_robot else f"{session.robot:>10} {line}", flush=True)

    def _commit(self, session: Session, record: StepRecord) -> None:
        """On a writer thread: make the record durable, publish it, go on with the next step, then
        save the state if a checkpoint is due.

        The store is written outside the session's lock (nothing else touches it while the session
        waits for its commit), so an event for it meanwhile holds up no thread."""
        try:
            with session.io_lock:
                if session.waiting != "commit":
                    return  # removed meanwhile
                session.store.commit(session.cycle.learner, record, defer=True)
        except Exception as exc:
            self._fail(session, exc)
            return
        committed = time.monotonic()

        def work() -> None:
            self._publish(session.robot, record)
            session.shown = session.cycle.learner.shown(session.robot)
            self.node.put(keys.tables(session.robot), session.shown)
            session.steps += 1
            session.degraded += record.degraded
            self.node.stepped(session.robot, record.step)
            if not self.settings.quiet:
                line = describe_step(record, self.catalogue.categories)
                print(line if self.one_robot else f"{session.robot:>10} {line}", flush=True)
            if session.on_step is not None:
                session.on_step(session, session.step_began, committed, record)
            session.waiting = "timer"
            interval = self.settings.step_interval
            if interval:  # a step every interval from its start (at once when it took longer); one robot's
                # learner always waited the interval after a step's end
                session.scheduled = (
                    committed + interval if self.one_robot else max(session.step_began + interval, committed)
                )
                self._schedule(session.scheduled, session.robot, "begin")
            else:
                self._begin(session)

        self._guarded(session, work, stopped_too=True)
        try:  # the state's checkpoint once the step is told and the next one under way: it is no part of the step
            with session.io_lock:
                session.store.save_due()
        except Exception as exc:
            self._fail(session, exc)

    def _fail(self, session: Session, exc: Exception) -> None:
        """Stop ``session`` for ``exc``, raised outside its lock (by its store), as ``_guarded`` stops one."""

        def reraise() -> None:
            raise exc

        self._guarded(session, reraise)

    # --- time -----------------------------------------------------------------------------------
    def _schedule(self, when: float, robot: str, kind: str) -> None:
        with self._timer_cond:
            heapq.heappush(self._timers, (when, next(self._timer_order), robot, kind))
            if self._timers[0][0] == when:  # due before the one it sleeps for: wake it (else a wake-up a push)
                self._timer_cond.notify()

    def _run_timers(self) -> None:
        while not self._stop.is_set():
            with self._timer_cond:
                now = time.monotonic()
                if not self._timers or self._timers[0][0] > now:
                    wait = min(0.5, self._timers[0][0] - now) if self._timers else 0.5
                    self._timer_cond.wait(wait)
                    continue
                _, _, robot, kind = heapq.heappop(self._timers)
            if kind == "forget":
                self._forget_gone()
                continue
            session = self.sessions.get(robot)
            if session is None:
                continue
            if kind == "expire":
                self._guarded(session, functools.partial(self._expire, session))
            else:
                self._guarded(session, functools.partial(self._begin, session))

    def _forget_gone(self) -> None:
        """With ``discover``: end the sessions of robots whose services have all been gone a while."""
        now = time.monotonic()
        with self._lock:
            gone = [
                r
                for r, since in self._gone_since.items()
                if r in self.sessions and now - since >= self.settings.forget_after
            ]
        for robot in gone:
            self.remove(robot)
        self._schedule(now + max(0.5, self.settings.forget_after / 4), "", "forget")

    def forget_gone_robots(self) -> None:
        """From now on end, now and then, the sessions of robots whose services have all gone."""
        self._schedule(time.monotonic() + self.settings.forget_after, "", "forget")

    def none_served(self, robots: Sequence[str]) -> Exception | None:
        """When not one of ``robots`` is served, for good (none could be opened, or each session
        failed; none is still opening): what stopped the first."""
        with self._lock:
            if self._opening or not robots or any(robot not in self.errors for robot in robots):
                return None
            return self.errors[robots[0]]

    def finished(self) -> bool:
        """Every session has done its ``learner.steps`` (or ``duration``), or an operator stopped it."""
        sessions = list(self.sessions.values())
        return bool(sessions) and not self._opening and all(s.waiting == "done" for s in sessions)

    def close(self) -> None:
        self._stop.set()
        with self._timer_cond:
            self._timer_cond.notify()
        self._timer_thread.join(timeout=2)
        self.node.unwatch_tokens()
        self._openers.shutdown(wait=True)
        self._writers.shutdown(wait=True)
        for robot in list(self.sessions):
            self.remove(robot)

    def serve(self, robots: Sequence[str], stop: threading.Event) -> None:
        """Serve ``robots`` (and, with ``learner.discover``, every robot it sees) until ``stop``, or
        until every session is done (its ``learner.steps`` or ``duration``; with ``one_robot``, an
        operator's stop too); then close. Raises what stopped the sessions when not one is served."""
        settings = self.settings
        try:
            for robot in robots:
                self.add(robot)
            if settings.discover:
                self.forget_gone_robots()
            if not self.one_robot:
                log.info(
                    "learner host serving %s%s",
                    ", ".join(robots) or "no robot yet",
                    " and every robot it sees" if settings.discover else "",
                )
            while not stop.wait(0.2):
                if (settings.steps or settings.duration or self.one_robot) and self.finished():
                    break
                unusable = None if settings.discover else self.none_served(robots)
                if unusable is not None:  # serving no one, for good: say why (78 when a retry cannot help)
                    raise unusable
        finally:
            self.close()
        for robot, why in self.failed.items():
            log.error("robot %s: session stopped: %s", robot, why)


def main(config: LearnerConfig, stop: threading.Event) -> int:
    """``manami run learner --robots r1,r2`` (or ``learner.discover``)."""
    if config.bus.mode == "auto":
        # a client of the router even beside it: one link, which stays put while robots' peers join and
        # leave the mesh (as a peer, the routes to its robots' tokens change with each of them)
        config = with_bus(config, msgspec.structs.replace(config.bus, mode="client"))
    with FleetNode("learner", config) as node:
        LearnerHost(config, node, stop=stop).serve(config.robots, stop)
    return 0
