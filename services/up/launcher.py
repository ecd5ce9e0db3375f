"""Start a set of services as separate processes, keep them running, and stop them quickly.

The router comes first (and is waited for until it accepts connections); then the sensors,
actuators and the participant; the learner last (it waits for the others' liveliness tokens).
Service logs go to ``<log_dir>/<name>.log``; the learner's step lines go to ``learner_stdout``.

``supervise`` keeps a session alive: a service that ends is started again after a backoff
(``RestartPolicy``: 0.25 s, doubling to 5 s); one that ends 5 times within 60 s is given up on, and
so is one that exits ``CANNOT_START`` (78: its back-end cannot start, a bad setting, a missing or
foreign file, its data folder in use; trying again would not help).
The learner resumes from its checkpoint, so a restart loses no step and takes none twice; it ending
by itself (exit code 0) ends the session. ``stop`` ends the learner first (it saves its state, and
drops a step under way), then every other service at once, the router last. Each service runs in a
process group of its own, so a terminal's Ctrl-C reaches the launcher alone and that order holds: a
learner that saw its sensors end before its own stop would learn their silence as a step.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from protocol.services import SERVICES, launch_order, names
from services.common.service import CANNOT_START
from services.learner.folderlock import INHERITED_FD, FolderLock
from services.up.processes import ServiceProcess, ensure_free, service_command, wait_for_port

#: the launch order, from the service table's dataflow (protocol/services.py): the router first, the
#: learner after every service that hears what it puts
ORDER = launch_order(SERVICES)

#: how often ``supervise`` looks at its processes
POLL_SECONDS = 0.05


@dataclass
class RestartPolicy:
    """When to start a dead service again: ``first`` s after its first death, doubling up to
    ``longest``; never again once it died ``deaths`` times within ``window`` s (a pure core)."""

    first: float = 0.25
    longest: float = 5.0
    deaths: int = 5
    window: float = 60.0
    _died: dict[str, deque[float]] = field(default_factory=dict)

    def died(self, name: str, now: float) -> float | None:
        """Record a death of ``name`` at ``now``: the delay before its restart, or ``None``: give up."""
        recent = self._died.setdefault(name, deque())
        recent.append(now)
        while recent and recent[0] <= now - self.window:
            recent.popleft()
        if len(recent) >= self.deaths:
            return None
        return min(self.longest, self.first * 2.0 ** (len(recent) - 1))


@dataclass(frozen=True)
class Outcome:
    """How ``supervise`` ended: ``reason`` is "finished" (the learner ended by itself), "stopped"
    (the stop event), "duration" (``until`` passed), "gave up" or "cannot start" (``service``)."""

    reason: str
    service: str | None = None
    code: int | None = None


def log_tail(path: Path, lines: int) -> list[str]:
    return path.read_text(errors="replace").splitlines()[-lines:] if path.exists() else []


def cannot_start_line(name: str, log: Path) -> str:
    """What ``manami up`` says of a service that exited ``CANNOT_START``: its name and its one line."""
    last = log_tail(log, 1)
    reason = last[0] if last else "no reason given"
    for prefix in (f"manami {name}: ", f"{name}: "):
        reason = reason.removeprefix(prefix)
    return f"manami up: {name} stopped, and a restart would not help: {reason} (in {log})"


class Launcher:
    def __init__(
        self,
        services: Sequence[str],
        config: str | os.PathLike[str] | None,
        overrides: Mapping[str, Any],
        router_listen: str | None,
        log_dir: str | os.PathLike[str],
        learner_stdout: int | IO[Any] | None = None,
        env: Mapping[str, str] | None = None,
        stop_timeout: float = 5.0,
        per_service: Mapping[str, Mapping[str, Any]] | None = None,
        policy: RestartPolicy | None = None,
        folder_lock: FolderLock | None = None,
    ) -> None:
        """``per_service``: overrides for one service only, on top of ``overrides`` (its TLS identity).

        ``folder_lock``: the data folder's lock, held by the caller; the learner inherits it."""
        unknown = sorted(set(services) - set(ORDER))
        if unknown:
            raise ValueError(f"unknown services {unknown}; expected some of {list(ORDER)}")
        self.services = [name for name in ORDER if name in services]
        self.config = config
        self.overrides = dict(overrides)
        self.router_listen = router_listen
        self.log_dir = Path(log_dir)
        self.learner_stdout = learner_stdout
        self.env = env
        self.stop_timeout = stop_timeout
        self.per_service = {name: dict(fields) for name, fields in (per_service or {}).items()}
        self.policy = policy or RestartPolicy()
        self.folder_lock = folder_lock
        self.processes: dict[str, ServiceProcess] = {}
        #: how many times each service was started again this session
        self.restarts: dict[str, int] = {name: 0 for name in self.services}

    def start_one(self, name: str, extra: Mapping[str, Any] | None = None) -> ServiceProcess:
        overrides = dict(self.overrides)
        if name == "router":
            overrides = {k: v for k, v in overrides.items() if not k.startswith("bus.")}
            overrides["router.listen"] = [self.router_listen]
        overrides.update(self.per_service.get(name, {}))
        overrides.update(extra or {})
        argv, secrets = service_command(name, self.config, overrides)
        env: Mapping[str, str] | None = (
            {**(os.environ if self.env is None else self.env), **secrets} if secrets else self.env
        )
        inherited: tuple[int, ...] = ()
        if name == "learner" and self.folder_lock is not None:
            inherited = (self.folder_lock.descriptor,)
            env = {**(os.environ if env is None else env), INHERITED_FD: str(self.folder_lock.descriptor)}
        process = ServiceProcess(
            name,
            argv,
            log_path=self.log_dir / f"{name}.log",
            stdout=self.learner_stdout if name == "learner" else None,
            env=env,
            pass_fds=inherited,
            own_group=True,  # Ctrl-C reaches us alone: the learner must stop before the services it waits on
        )
        self.processes[name] = process
        return process

    def start(self, router_timeout: float = 20.0, stop: threading.Event | None = None) -> None:
        """Start every service in order (until ``stop`` is set)."""
        try:
            for name in self.services:
                if stop is not None and stop.is_set():
                    return
                if name == "router":
                    assert self.router_listen is not None
                    ensure_free(self.router_listen)  # else we would wait for, and join, someone else's router
                process = self.start_one(name)
                if name == "router":
                    assert self.router_listen is not None
                    wait_for_port(self.router_listen, router_timeout, process)
        except BaseException:
            self.stop()
            raise

    def overran(self, name: str) -> bool:
        """Service ``name``, at its last stop, did not end within the stop's timeout (``ServiceProcess.overran``)."""
        process = self.processes.get(name)
        return process is not None and process.overran

    def exited(self) -> dict[str, int]:
        """Services that have ended, with their exit codes."""
        return {name: p.popen.returncode for name, p in self.processes.items() if not p.running()}

    def wait(self, name: str, timeout: float | None = None, poll: float = 0.1) -> int | None:
        """Wait for service ``name`` to end by itself; ``None`` if still running after ``timeout``."""
        deadline = None if timeout is None else time.monotonic() + timeout
        process = self.processes[name]
        while process.running():
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(poll)
        return process.popen.returncode

    def supervise(
        self,
        stop: threading.Event,
        until: float | None = None,
        restart_overrides: Callable[[str], Mapping[str, Any] | None] | None = None,
        say: Callable[[str], None] = print,
        tail_lines: int = 5,
    ) -> Outcome:
        """Keep the services running until ``stop`` is set, the learner ends by itself, the monotonic
        time ``until`` passes, or a service is given up on; ``say`` tells of every death and restart.

        ``restart_overrides(name)``: extra overrides for a restart of ``name`` (the learner's steps
        left), or ``None``: do not restart it, its part is done (the session is then finished).
        """
        due: dict[str, float] = {}  # dead services and when to start them again
        while not stop.is_set():
            now = time.monotonic()
            cannot_start: Outcome | None = None
            for name, process in list(self.processes.items()):
                if name in due or process.running():
                    continue
                code = process.stop()  # reaped; closes its log
                if name == "learner" and code == 0:
                    return Outcome("finished", name, code)
                log = self.log_dir / f"{name}.log"
                if code == CANNOT_START:  # its one line says why; all of them, when several cannot
                    say(cannot_start_line(name, log))
                    cannot_start = cannot_start or Outcome("cannot start", name, code)
                    continue
                delay = self.policy.died(name, now)
                if delay is None:
                    say(
                        f"manami up: {name} ended with exit code {code}, {self.policy.deaths} times within"
                        f" {self.policy.window:g} s: giving up on it and stopping; the end of {log}:"
                    )
                    for line in log_tail(log, tail_lines):
                        say(f"    {line}")
                    return Outcome("gave up", name, code)
                say(f"manami up: {name} ended with exit code {code}; starting it again in {delay:g} s")
                due[name] = now + delay
            if cannot_start is not None:
                return cannot_start
            for name, when in sorted(due.items(), key=lambda item: item[1]):
                if now < when:
                    continue
                extra = restart_overrides(name) if restart_overrides is not None else {}
                if extra is None:
                    return Outcome("finished", name)
                del due[name]
                self.start_one(name, extra)
                self.restarts[name] = self.restarts.get(name, 0) + 1
                say(f"manami up: {name} started again (restart {self.restarts[name]})")
            if until is not None and now >= until:
                return Outcome("duration")
            stop.wait(POLL_SECONDS)
        return Outcome("stopped")

    def stop(self) -> dict[str, int]:
        """Stop every service: the learner first (it saves its state), then the others at once, the
        router last; their exit codes."""
        codes: dict[str, int] = {}
        learner, router = names(SERVICES, "learner"), names(SERVICES, "router")
        batches = [learner, [n for n in self.processes if n not in learner + router], router]
        for batch in batches:
            present = [name for name in batch if name in self.processes]
            for name in present:
                self.processes[name].signal(signal.SIGTERM)
            for name in present:
                codes[name] = self.processes[name].stop(self.stop_timeout, signalled=True)
        return codes

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
