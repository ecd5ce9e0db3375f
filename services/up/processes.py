"""Service processes owned by a launcher (``manami up``, the benchmark, the test fixtures).

Each process is started with ``python -m services.cli run NAME`` and the launcher's overrides as
``--set`` pairs, so its command line shows exactly what it runs with; all but the secret ones
(``web.token``), which reach the one service that needs them through its environment. Stopping:
SIGTERM, wait, then (every thread's stack asked into its log with ``DUMP_STACKS``) SIGKILL of the
Popen we own, never anything found by name. On Linux a child also gets SIGTERM when its launcher
dies (PR_SET_PDEATHSIG), so nothing outlives a killed launcher.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from services.common.private_files import open_private
from services.common.config import secret_variable
from services.config import SECRET_FIELDS
from services.common.service import DUMP_STACKS

_PR_SET_PDEATHSIG = 1
#: how long a hung service is given to write its stacks to its log before it is killed
DUMP_SECONDS = 0.5


def _die_with_parent() -> None:
    # a shell starts a background job (`make test &`, nohup) with SIGINT ignored, and that would
    # pass on to every child: Ctrl-C (SIGINT) must stop a service whoever started it
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def toml_value(value: Any) -> str:
    """A Python value as a TOML literal, for ``--set FIELD=VALUE``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a TOML value")


def service_argv(name: str, config: str | os.PathLike[str] | None, overrides: Mapping[str, Any]) -> list[str]:
    """The command line of service ``name``; a secret field among ``overrides`` is refused (``service_command``)."""
    secret = [field for field in overrides if field in SECRET_FIELDS]
    if secret:
        raise ValueError(
            f"{secret[0]} is a secret: it reaches a service through its environment (service_command), never"
            " its command line"
        )
    argv = [sys.executable, "-m", "services.cli", "run", name]
    if config is not None:
        argv += ["--config", str(config)]
    for field, value in overrides.items():
        argv += ["--set", f"{field}={toml_value(value)}"]
    return argv


def service_command(
    name: str, config: str | os.PathLike[str] | None, overrides: Mapping[str, Any]
) -> tuple[list[str], dict[str, str]]:
    """The command line of service ``name`` and the environment variables to add to its own.

    A secret field of ``overrides`` (``web.token``) goes to the environment (``MANAMI__WEB__TOKEN``,
    readable by the process's own user only, where ``ps`` shows a command line to everyone), and only
    to the service of its section (the web service's token to the web service alone)."""
    public = {field: value for field, value in overrides.items() if field not in SECRET_FIELDS}
    secrets = {
        secret_variable(field): toml_value(value)
        for field, value in overrides.items()
        if field in SECRET_FIELDS and field.split(".", 1)[0] == name
    }
    return service_argv(name, config, public), secrets


class ServiceProcess:
    """One service process; ``stop`` ends it (SIGTERM, then SIGKILL after ``timeout``)."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        log_path: str | os.PathLike[str] | None = None,
        stdout: int | IO[Any] | None = None,
        env: Mapping[str, str] | None = None,
        cwd: str | os.PathLike[str] | None = None,
        pass_fds: Sequence[int] = (),
        own_group: bool = False,
        stdin: int | IO[Any] = subprocess.DEVNULL,
    ) -> None:
        """``pass_fds``: descriptors the process inherits (its data folder's lock, for the learner).
        ``stdin``: a pipe for a process driven a line at a time (the fault scenarios' seats).

        ``own_group``: the process gets a process group of its own, so a terminal's Ctrl-C (sent to
        the launcher's group) reaches the launcher alone, which then stops its services in order."""
        self.name = name
        self.argv = list(argv)
        self.log_path = Path(log_path) if log_path is not None else None
        self._log: IO[bytes] | None = None
        if self.log_path is not None:
            self._log = open_private(self.log_path, "ab")
        #: it did not end within ``stop``'s timeout of SIGTERM: its stacks were asked for, then it was killed
        #: (it may end by itself while it writes them, with its own exit code: the overrun stands all the same)
        self.overran = False
        self.popen = subprocess.Popen(
            self.argv,
            stdout=self._log if stdout is None else stdout,
            stderr=self._log if self._log is not None else None,
            stdin=stdin,
            env=dict(env) if env is not None else None,
            cwd=cwd,
            pass_fds=tuple(pass_fds),
            process_group=0 if own_group else None,
            preexec_fn=_die_with_parent,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def signal(self, signum: int) -> None:
        if self.running():
            self.popen.send_signal(signum)

    def kill(self) -> None:
        """SIGKILL now (fault-injection tests); reaps the process."""
        if self.running():
            self.popen.kill()
        self.popen.wait()
        self.stop()

    def stop(self, timeout: float = 5.0, signalled: bool = False) -> int:
        """End the process; returns its exit code (negative: killed by that signal).

        ``signalled``: SIGTERM was already sent (a second one could reach it while it exits)."""
        if self.running():
            if not signalled:
                self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.overran = True
                self.dump_stacks()
                self.popen.kill()
                self.popen.wait()
        for pipe in (self.popen.stdin, self.popen.stdout, self.popen.stderr):
            if pipe is not None:
                pipe.close()
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.popen.returncode

    def dump_stacks(self) -> None:
        """Have a hung service write every thread's stack to its log (``DUMP_STACKS``), before it is killed.

        The dump is written by a C signal handler, whatever the Python threads are doing; a moment is
        left for it to reach the log. (A process that never set the handler up ends on it instead.)"""
        if self.running():
            self.popen.send_signal(DUMP_STACKS)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(DUMP_SECONDS)

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path and self.log_path.exists() else ""

    def rss_kib(self) -> int | None:
        """Resident memory (VmRSS) in KiB, while running."""
        try:
            for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        except OSError:
            return None
        return None


def endpoint_address(endpoint: str) -> tuple[str, int]:
    """``tcp/127.0.0.1:7447`` -> ``("127.0.0.1", 7447)``; the address to dial a listening endpoint
    (``tls/`` endpoints too: TLS runs over TCP)."""
    protocol, _, address = endpoint.partition("/")
    if protocol not in ("tcp", "tls") or ":" not in address:
        raise ValueError(f"endpoint {endpoint!r}: expected tcp/HOST:PORT or tls/HOST:PORT")
    host, _, port = address.rpartition(":")
    host = host.strip("[]")
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    return host, int(port)


def connect_endpoint(listen: str) -> str:
    """The endpoint that dials a listening one on this machine, in the same protocol."""
    host, port = endpoint_address(listen)
    return f"{listen.partition('/')[0]}/{host}:{port}"


def accepts_connections(endpoint: str, timeout: float = 0.5) -> bool:
    """Whether something accepts TCP connections on ``endpoint`` now."""
    try:
        with socket.create_connection(endpoint_address(endpoint), timeout=timeout):
            return True
    except OSError:
        return False


def local_router(listen: str) -> str | None:
    """The endpoint of the router of this machine (``router.listen``, as ``manami up`` starts it) when
    one accepts connections there, else ``None``."""
    endpoint = connect_endpoint(listen)
    return endpoint if accepts_connections(endpoint) else None


def wait_for_port(endpoint: str, timeout: float, process: ServiceProcess | None = None) -> None:
    """Wait until something accepts TCP connections on ``endpoint``; raises RuntimeError after ``timeout``."""
    host, port = endpoint_address(endpoint)
    deadline = time.monotonic() + timeout
    while True:
        if process is not None and not process.running():
            raise RuntimeError(f"{process.name} exited with {process.popen.returncode} before listening on {endpoint}")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            if time.monotonic() >= deadline:
                raise RuntimeError(f"nothing listens on {endpoint} after {timeout:g} s") from None
            time.sleep(0.02)


def ensure_free(endpoint: str) -> None:
    """Raise RuntimeError when something already listens on ``endpoint`` (another robot's router?)."""
    host, port = endpoint_address(endpoint)
    listen_host = endpoint.partition("/")[2].rpartition(":")[0].strip("[]") or "0.0.0.0"
    with socket.socket(socket.AF_INET6 if ":" in listen_host else socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # connections in TIME_WAIT are no listener
        try:
            sock.bind((listen_host, port))
        except OSError as exc:
            raise RuntimeError(
                f"cannot listen on {endpoint}: {exc.strerror}; choose another endpoint (--listen)"
            ) from None


def ephemeral_ports(path: Path = Path("/proc/sys/net/ipv4/ip_local_port_range")) -> range:
    """The ports the kernel gives outgoing connections and binds to port 0 (``ip_local_port_range``)."""
    try:
        low, high = (int(field) for field in path.read_text().split())
    except (OSError, ValueError):
        return range(32768, 61000)  # Linux's default
    return range(low, high + 1)


def picked_ports(ephemeral: range) -> range:
    """Where ``free_port`` picks: the 12,000 ports below the ephemeral range (or, when that range starts
    too low to leave them, those above it)."""
    if ephemeral.start >= 1024 + 12000:
        return range(ephemeral.start - 12000, ephemeral.start)
    return range(ephemeral.stop, min(ephemeral.stop + 12000, 65536))


#: free_port's ports, and where this process's next pick begins (a random place, so that processes
#: picking at once, a test suite's workers, start far apart; each then walks on, never picking a port twice)
_PICKED: Sequence[int] = picked_ports(ephemeral_ports())
_next_pick = [random.SystemRandom().randrange(len(_PICKED))]
_pick_lock = threading.Lock()


def free_port() -> int:
    """A TCP port free on loopback now, for a test or a benchmark to give a process it starts.

    Not the kernel's pick (a bind to port 0): that port is one of the ephemeral range, which any
    process's next outgoing connection may take before the started process binds it (a browser's
    page then reached a Zenoh router there), or a probe of it may connect to itself."""
    with _pick_lock:
        for _ in range(len(_PICKED)):
            port = _PICKED[_next_pick[0] % len(_PICKED)]
            _next_pick[0] += 1
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                try:
                    sock.bind(("127.0.0.1", port))
                except OSError:
                    continue
                return port
    raise RuntimeError(f"no free TCP port on loopback (tried {min(_PICKED)} to {max(_PICKED)})")
