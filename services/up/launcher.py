"""Start a set of services as separate processes, in order, and stop them in reverse order.

The router comes first (and is waited for until it accepts connections); then the sensors,
actuators and the participant; the learner last (it waits for the others' liveliness tokens).
Service logs go to ``<log_dir>/<name>.log``; the learner's step lines go to ``learner_stdout``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from protocol.services import SERVICE_NAMES
from services.up.processes import ServiceProcess, ensure_free, service_argv, wait_for_port

#: the launch order is the service table's (protocol/services.py)
ORDER = SERVICE_NAMES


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
    ) -> None:
        """``per_service``: overrides for one service only, on top of ``overrides`` (its TLS identity)."""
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
        self.processes: dict[str, ServiceProcess] = {}

    def start_one(self, name: str, extra: Mapping[str, Any] | None = None) -> ServiceProcess:
        overrides = dict(self.overrides)
        if name == "router":
            overrides = {k: v for k, v in overrides.items() if not k.startswith("bus.")}
            overrides["router.listen"] = [self.router_listen]
        overrides.update(self.per_service.get(name, {}))
        overrides.update(extra or {})
        process = ServiceProcess(
            name,
            service_argv(name, self.config, overrides),
            log_path=self.log_dir / f"{name}.log",
            stdout=self.learner_stdout if name == "learner" else None,
            env=self.env,
        )
        self.processes[name] = process
        return process

    def start(self, router_timeout: float = 20.0) -> None:
        try:
            for name in self.services:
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

    def stop(self) -> dict[str, int]:
        """Stop every service, the learner first and the router last; their exit codes."""
        codes: dict[str, int] = {}
        for name in reversed(list(self.processes)):
            codes[name] = self.processes[name].stop(self.stop_timeout)
        return codes

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
