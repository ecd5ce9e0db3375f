"""What every service process shares: its command line, its stop signal, its back-end and its node.

Its session, token and status are its node's: ``Node`` here, ``FleetNode`` on the bus
(services/common/fleet_node.py), serving one robot or a fleet's.

A service is a thin ``main(config, stop) -> int`` around a pure core. Each one has the same command
line (``python -m services.<name>`` and ``manami run <name>``, services/run.py): ``--config FILE``,
``--set FIELD=VALUE``, ``--connect``/``--listen ENDPOINT``, ``--mode``.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import faulthandler
import logging
import os
import queue
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, NoReturn, Protocol, TypeVar

import msgspec
import zenoh

from protocol.bus import Counters
from protocol.errors import Permanent
from services.common.backends import BackendError, backend_env_var, chosen_backend_name, load_backend
from services.common.config import RobotConfig, add_config_arguments, with_bus
from services.common.extras import missing_extra
from services.common.options import OptionError, read_options
from services.common.security import own_identity

log = logging.getLogger(__name__)

#: how often a main loop waiting for work looks at its stop flag
POLL_SECONDS = 0.2
#: how many messages a service's main thread may fall behind before new ones are dropped (counted
#: per key): a flood then costs a bounded amount of memory, not all of it
INBOX_SIZE = 1024

#: the configuration a service's ``main`` is handed: services/config.py's ``Config``, which the service
#: reads through ``RobotConfig`` and its own section
_Config = TypeVar("_Config", bound=RobotConfig)

#: a service's exit code when it cannot start and a restart would not help (a ``Permanent`` error: its
#: back-end or its choice, a setting, a missing or foreign file, its data folder in use)
CANNOT_START = 78  # EX_CONFIG of sysexits.h

#: what a service stops on with ``CANNOT_START``: a retry cannot fix it
PERMANENT: tuple[type[BaseException], ...] = (Permanent, FileNotFoundError)


def add_service_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", help="Zenoh endpoint to connect to (bus.connect)"
    )
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="Zenoh endpoint to listen on (bus.listen)"
    )
    parser.add_argument("--mode", choices=["auto", "peer", "client"], help="Zenoh mode (bus.mode; default auto)")
    parser.add_argument(
        "--robots",
        metavar="NAMES",
        help="serve these robots (comma-separated) from this one process (robots): the learner host, or the"
        " simulated sensors, actuators and participant of a fleet",
    )


def service_overrides(args: argparse.Namespace) -> dict[str, Any]:
    robots = getattr(args, "robots", None)
    return {
        "bus.connect": args.connect,
        "bus.listen": args.listen,
        "bus.mode": args.mode,
        "robots": [name.strip() for name in robots.split(",") if name.strip()] if robots else None,
    }


def setup_logging() -> None:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s: %(message)s")


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM, so a main loop ends cleanly (closing its session).

    The handler only writes a byte to a pipe, and a thread sets the event: a handler runs between
    two bytecodes of the main thread, maybe while that thread holds the event's lock, maybe inside
    itself when a second signal comes, and ``Event.set`` there would wait on that lock forever.
    """
    stop = threading.Event()
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)

    def handler(signum: int, frame: object) -> None:
        try:
            os.write(write_fd, b"s")
        except OSError:  # the pipe is full of earlier signals: one is enough
            pass

    def watch() -> None:
        while True:
            data = os.read(read_fd, 64)
            if not data or b"q" in data:
                return
            stop.set()

    watcher = threading.Thread(target=watch, name="stop-on-signals", daemon=True)
    watcher.start()
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        with contextlib.suppress(OSError):
            os.write(write_fd, b"q")
        watcher.join(timeout=1.0)
        os.close(write_fd)
        if not watcher.is_alive():
            os.close(read_fd)


def wait_for_stop(stop: threading.Event) -> None:
    """On the main thread: wait for ``stop``, waking every ``POLL_SECONDS``. A signal the kernel hands
    to another thread (zenoh's) interrupts no lock wait of the main thread, and Python runs its handler
    only when the main thread runs again: an untimed ``stop.wait()`` then never ended (a participant
    went on 30 s after its SIGTERM, its main thread in ``Event.wait``, its handler never run)."""
    while not stop.wait(POLL_SECONDS):
        pass


def end_process(code: int) -> NoReturn:
    """End a service's process with ``code`` once its ``main`` has returned, everything closed.

    The exit handlers run (logging's flush and close) and stdio is flushed; then the process ends
    without the interpreter's teardown of its modules, which frees what the kernel frees anyway and
    was most of a stop: a range service closed its sessions 0.1 s after SIGTERM, then took 0.2 s
    (idle) to 1.6 s (two busy cores) to tear down zenoh, NumPy and OpenCV. A thread still at work
    (none is, after a main returns) is waited for, as ``sys.exit`` waits."""
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(code)
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


#: the signal that makes a service write every thread's stack to stderr (its log): a launcher sends
#: it before it SIGKILLs a service that did not end on SIGTERM, so the log says where it hung
DUMP_STACKS = signal.SIGUSR1


def run_main(name: str, main: Callable[[_Config, threading.Event], int], config: _Config) -> int:
    """Run a service's ``main``; ``CANNOT_START`` (one line on stderr) when it stops on an error that
    a restart would not fix (``PERMANENT``). ``bus.tls.dir`` naming a folder of identities, one a
    service, gives this service its own (``own_identity``), whichever way it was started."""
    tls = own_identity(name, config.bus.tls)
    if tls != config.bus.tls:
        config = with_bus(config, msgspec.structs.replace(config.bus, tls=tls))
    setup_logging()
    faulthandler.register(DUMP_STACKS, file=sys.stderr, all_threads=True)
    try:
        with stop_on_signals() as stop:
            try:
                return main(config, stop)
            except BackendError as exc:  # its message names the service already
                print(exc, file=sys.stderr)
                return CANNOT_START
            except PERMANENT as exc:
                print(f"manami {name}: {exc}", file=sys.stderr)
                return CANNOT_START
            except ModuleNotFoundError as exc:  # an extra not installed: installing it is the fix, not a retry
                line = missing_extra(exc, f"manami {name}")
                if line is None:
                    raise
                print(line, file=sys.stderr)
                return CANNOT_START
            except (ValueError, RuntimeError, OSError, zenoh.ZError) as exc:
                print(f"manami {name}: {exc}", file=sys.stderr)
                return 2
    finally:
        # stopped: a second signal (a launcher's after a terminal's to the group) must not kill the
        # exit, and Python resets its own handlers to the default while it finalizes
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)


def make_backend(service: str, config: RobotConfig, registry: Mapping[str, str], **provided: Any) -> Any:
    """Construct the service's back-end as ``cls(options, **provided)``.

    ``options`` is the config's ``[<service>.options]`` read as the class's ``Options`` struct
    (``read_options``: an unknown option or a wrong value is an error naming it); of ``provided``
    (what the service can hand a back-end, such as the simulated participant's feed), only the
    keywords the class names in its ``provided`` are passed.
    """
    settings = config.service(service)
    cls = load_backend(service, settings.backend, registry, "simulated")
    owner = f"{service}.options: {cls.__name__}"
    kind = getattr(cls, "Options", None)
    if not (isinstance(kind, type) and issubclass(kind, msgspec.Struct)):
        raise BackendError(f"{owner}: the back-end declares no Options struct (docs/adding-a-backend.md)")
    try:
        options = read_options(owner, kind, settings.options)
    except OptionError as exc:
        raise BackendError(str(exc)) from exc
    wanted = {k: v for k, v in provided.items() if k in getattr(cls, "provided", ())}
    try:
        return cls(options, **wanted)
    except (TypeError, ValueError) as exc:
        raise BackendError(f"{owner}: {exc}") from exc


def backend_start_error(service: str, choice: str, registry: Mapping[str, str], exc: BaseException) -> BackendError:
    """One line: which back-end could not start, why, and how to choose another."""
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else "no reason given"
    others = [name for name in sorted(registry) if name != choice]
    other = "simulated" if "simulated" in others else (others[0] if others else "NAME")
    return BackendError(
        f'{service}: back-end "{choice}" cannot start: {reason} ({type(exc).__name__}); choose another with'
        f" --set {service}.backend={other} or {backend_env_var(service)}={other}"
        + (f" (one of {', '.join(others)})" if len(others) > 1 else "")
    )


@contextlib.contextmanager
def open_backend(service: str, config: RobotConfig, registry: Mapping[str, str], **provided: Any) -> Iterator[Any]:
    """``make_backend``, entered; a back-end that fails to construct or open raises ``backend_start_error``."""
    choice = chosen_backend_name(service, config.service(service).backend, "simulated")
    with contextlib.ExitStack() as stack:
        try:
            backend = stack.enter_context(make_backend(service, config, registry, **provided))
        except BackendError:
            raise
        except Exception as exc:  # a missing device or library (gpiozero's BadPinFactory, no camera, no sound card)
            raise backend_start_error(service, choice, registry, exc) from exc
        yield backend


def backend_counters(backends: Iterable[Any]) -> list[Counters]:
    """The counters of the sessions ``backends`` opened themselves (a browser back-end's ``bus_counters``),
    for the node's status (``Node.more_counters``)."""
    return [c for c in (getattr(backend, "bus_counters", None) for backend in backends) if c is not None]


class Alive(Protocol):
    def __contains__(self, service: object) -> bool: ...

    def current(self) -> frozenset[str]: ...

    def wait_for(
        self, services: Iterable[str], timeout: float, stop: threading.Event | None = None
    ) -> frozenset[str]: ...


class Node(Protocol):
    """What a service's one loop needs of its node, serving the robots it is given (one, or a fleet's):
    ``FleetNode`` on the bus (services/common/fleet_node.py; ``robots_node`` makes one robot's or a
    fleet's, ``robot_node`` one robot's), ``FakeNode`` (services/common/fake_node.py) in memory. Keys
    are given for any robot (``manami/*/...``); a node serving one robot declares that robot's own keys
    only. The sensors, actuators, participant and learner run on it."""

    counters: Counters
    more_counters: list[Counters]
    details: Callable[[str], dict[str, Any]]
    core_stale: Callable[[str], int]

    def subscribe(self, key: str, kind: Any, handler: Callable[[Any], None]) -> None: ...

    def serve(self, key: str, answer: Callable[[str], Any | None]) -> None: ...

    def serve_asked(self, key: str, answer: Callable[[str, Any], Any | None]) -> None: ...

    def publishes(self, key: str) -> None: ...

    def put(self, key: str, message: Any) -> None: ...

    def fetch(self, key: str, kind: Any, parameters: str, timeout: float) -> Any | None: ...

    def watch_services(self, robot: str, on_change: Callable[[str, bool], None]) -> Alive: ...

    def watch_tokens(self, key: str, on_token: Callable[[str, bool], None]) -> None: ...

    def unwatch_tokens(self) -> None: ...

    def stepped(self, robot: str, step: int) -> None: ...

    def add(self, robot: str) -> None: ...

    def remove(self, robot: str) -> None: ...

    def __enter__(self) -> Node: ...

    def __exit__(self, *exc: object) -> None: ...


def inbox(size: int = INBOX_SIZE) -> queue.Queue[Any]:
    """A bounded queue from Zenoh's thread to the main thread; subscribe with its ``put_nowait``
    (``protocol.bus.subscribe`` counts a message that finds it full as dropped)."""
    return queue.Queue(maxsize=size)


def drain(inbox: queue.Queue[Any], stop: threading.Event) -> Iterator[Any]:
    """Items of ``inbox`` until ``stop`` is set."""
    while not stop.is_set():
        try:
            yield inbox.get(timeout=POLL_SECONDS)
        except queue.Empty:
            continue
