"""Real processes for tests and experiments: a robot of its own on loopback, and ways to drive it.

``TestRobot`` gives its user its own robot id, a free loopback port for the router (multicast
scouting is off in every manami process) and a config file with short deadlines. ``start`` starts a
service as a real process (``python -m services.cli run NAME``), ``manami`` runs a ``manami``
command (``inject``, ``echo``, ``status``, ...) with a timeout. ``stop_all`` ends every process it
started (SIGTERM, then SIGKILL of the Popen it owns, never by name). ``TwoHosts`` makes a robot
and a PC of two network namespaces joined by a veth pair (root only), whose link can be cut.
tests/conftest.py makes fixtures of them; services/faults runs its scenarios on them.

In one process, on real Zenoh: ``loopback_router`` is a router on a free loopback port, and
``BusRobots`` plays robots' services to a learner (their tokens, their answers, step by step).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, get_args

import zenoh

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.codec import decode_checked, encode
from protocol.messages import (
    ActionCommand,
    Actuator,
    ActuatorDone,
    DistanceReading,
    Emotion,
    EmotionReading,
    SenseRequest,
    StepRecord,
    TalkReading,
)
from protocol.sensors import SENSORS
from protocol.services import STEP_SERVICES
from protocol.steplog import read_steps, step_log_path
from services.up.processes import ServiceProcess, free_port, service_command, wait_for_port

ROOT = Path(__file__).resolve().parents[1]  # the checkout, the cwd of every process
_robots = itertools.count(1)
_hosts = itertools.count(1)

#: short deadlines: a missing answer costs a test a fraction of a second, not a minute
TEST_CONFIG = """\
robot = "{robot}"

[bus]
connect = ["{endpoint}"]

[router]
listen = ["{endpoint}"]

[learner]
data = "{data}"
durable = false
startup_timeout = 15.0

[learner.deadlines]
actuators = 2.0
talk = 2.0
distance = 2.0
emotion = 2.0
grace = 0.3
"""

#: the actuators ``ActuatorDone.service`` names, typed (the service table's: tests/protocol checks they agree)
ACTUATORS: tuple[Actuator, ...] = get_args(Actuator)


class TwoHosts:
    """Two network namespaces joined by a veth pair: ``robot`` at ``robot_ip``, ``pc`` at ``pc_ip``.

    Names are unique to this process and instance; ``teardown`` deletes both namespaces (and with
    them the veth pair). ``cut``/``restore`` take the link down and up (a cable pulled, Wi-Fi lost).
    """

    def __init__(self, tag: str | None = None) -> None:
        tag = tag or f"{os.getpid() % 100000}{next(_hosts)}"
        self.robot, self.pc = f"mn{tag}r", f"mn{tag}p"
        self.robot_ip, self.pc_ip = "10.231.7.1", "10.231.7.2"
        self._veth = (f"mv{tag}r", f"mv{tag}p")

    @staticmethod
    def unavailable() -> str | None:
        """Why namespaces cannot be made here, or ``None``."""
        if os.geteuid() != 0 or shutil.which("ip") is None:
            return "two-host runs need root and the ip command (network namespaces)"
        return None

    def setup(self) -> None:
        left, right = self._veth
        for command in (
            ["netns", "add", self.robot],
            ["netns", "add", self.pc],
            ["link", "add", left, "type", "veth", "peer", "name", right],
            ["link", "set", left, "netns", self.robot],
            ["link", "set", right, "netns", self.pc],
            ["-n", self.robot, "addr", "add", f"{self.robot_ip}/24", "dev", left],
            ["-n", self.pc, "addr", "add", f"{self.pc_ip}/24", "dev", right],
            ["-n", self.robot, "link", "set", left, "up"],
            ["-n", self.pc, "link", "set", right, "up"],
            ["-n", self.robot, "link", "set", "lo", "up"],
            ["-n", self.pc, "link", "set", "lo", "up"],
        ):
            subprocess.run(["ip", *command], check=True, capture_output=True, timeout=10)

    def teardown(self) -> None:
        for namespace in (self.robot, self.pc):  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "delete", namespace], capture_output=True, timeout=10)

    def run_in(self, namespace: str) -> list[str]:
        return ["ip", "netns", "exec", namespace]

    def _link(self, state: str) -> None:
        for namespace, device in ((self.robot, self._veth[0]), (self.pc, self._veth[1])):
            subprocess.run(
                ["ip", "-n", namespace, "link", "set", device, state], check=True, capture_output=True, timeout=10
            )

    def cut(self) -> None:
        self._link("down")

    def restore(self) -> None:
        self._link("up")


class Lab:
    """A lab network of namespaces: ``lab`` joined to each of ``hosts`` by a veth pair of its own.

    Host ``i`` is at ``10.232.<i+1>.2`` and reaches the lab at ``10.232.<i+1>.1`` (``lab_ip(i)``).
    Names are unique to this process and instance; ``teardown`` deletes every namespace.
    """

    def __init__(self, hosts: int, tag: str | None = None) -> None:
        tag = tag or f"{os.getpid() % 100000}{next(_hosts)}"
        self.lab = f"ml{tag}"
        self.hosts = [f"ml{tag}h{i}" for i in range(hosts)]
        self._veths = [(f"mv{tag}l{i}", f"mv{tag}h{i}") for i in range(hosts)]

    @staticmethod
    def lab_ip(index: int) -> str:
        return f"10.232.{index + 1}.1"

    @staticmethod
    def host_ip(index: int) -> str:
        return f"10.232.{index + 1}.2"

    def setup(self) -> None:
        commands = [["netns", "add", self.lab], ["-n", self.lab, "link", "set", "lo", "up"]]
        for index, (host, (left, right)) in enumerate(zip(self.hosts, self._veths)):
            commands += [
                ["netns", "add", host],
                ["-n", host, "link", "set", "lo", "up"],
                ["link", "add", left, "type", "veth", "peer", "name", right],
                ["link", "set", left, "netns", self.lab],
                ["link", "set", right, "netns", host],
                ["-n", self.lab, "addr", "add", f"{self.lab_ip(index)}/24", "dev", left],
                ["-n", host, "addr", "add", f"{self.host_ip(index)}/24", "dev", right],
                ["-n", self.lab, "link", "set", left, "up"],
                ["-n", host, "link", "set", right, "up"],
            ]
        for command in commands:
            subprocess.run(["ip", *command], check=True, capture_output=True, timeout=10)

    def teardown(self) -> None:
        for namespace in (*self.hosts, self.lab):
            subprocess.run(["ip", "netns", "delete", namespace], capture_output=True, timeout=10)

    @staticmethod
    def run_in(namespace: str) -> list[str]:
        return ["ip", "netns", "exec", namespace]


def wait_until(condition: Callable[[], Any], timeout: float, what: str, interval: float = 0.02) -> Any:
    """Poll ``condition`` until it is truthy; fail the test naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


@contextlib.contextmanager
def umask(mask: int) -> Iterator[None]:
    """This process's umask set to ``mask`` (and so every child's it starts), restored after."""
    before = os.umask(mask)
    try:
        yield
    finally:
        os.umask(before)


def not_private(*roots: Path) -> list[str]:
    """Every file under ``roots`` (and each root) that is not 0600, every folder not 0700, with its mode."""
    from services.common.private_files import PRIVATE_FILE, PRIVATE_FOLDER

    wrong = []
    for root in roots:
        for path in [root, *sorted(root.rglob("*"))]:
            if path.is_symlink():
                continue
            mode = stat.S_IMODE(path.stat().st_mode)
            if mode != (PRIVATE_FOLDER if path.is_dir() else PRIVATE_FILE):
                wrong.append(f"{path} {mode:04o}")
    return wrong


def step_record(**changes: Any) -> StepRecord:
    """A whole step record (step 3, a happy joke, no fault), with ``changes`` applied."""
    fields: dict[str, Any] = dict(
        robot="r1",
        algorithm="frac",
        step=3,
        state=1,
        category=2,
        action="joke_owl",
        talk_seconds=6.0,
        distance_cm=40.0,
        emotion=Emotion.HAPPY,
        score=3.0,
        next_state=2,
        reward=1.0,
        forgot=False,
        degraded=False,
        time=1700000000.5,
    )
    fields.update(changes)
    return StepRecord(**fields)


def logged_steps(folder: Path, algorithm: str = "frac") -> list[StepRecord]:
    """The records of ``<folder>/steps-<algorithm>.jsonl`` so far; none while it is missing."""
    path = step_log_path(folder, algorithm)
    if not path.exists():
        return []
    try:
        return list(read_steps(path))
    except Exception:  # a line being written right now: read again at the next poll
        return []


class TestRobot:
    """One robot's processes for one test."""

    __test__ = False

    def __init__(self, folder: Path, protocol: str = "tcp", robot: str = "") -> None:
        """``protocol="tls"``: the router's endpoint is tls/; each process then needs ``bus.tls`` set (and
        ``robot``, the id its services' certificates name). Else a robot id of its own."""
        self.folder = folder
        self.id = robot or f"t{os.getpid()}x{next(_robots)}"
        self.port = free_port()
        self.endpoint = f"{protocol}/127.0.0.1:{self.port}"
        self.data = folder / "data"
        self.logs = folder / "logs"
        self.config = folder / "manami.toml"
        self.config.write_text(TEST_CONFIG.format(robot=self.id, endpoint=self.endpoint, data=self.data))
        self.processes: list[ServiceProcess] = []
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.env.pop("MANAMI_CONFIG", None)

    def start(self, name: str, wait: bool = True, log_name: str | None = None, **overrides: Any) -> ServiceProcess:
        """Start service ``name``; ``overrides`` are config fields with ``__`` for dots."""
        fields = {key.replace("__", "."): value for key, value in overrides.items()}
        log_path = self.logs / f"{log_name or name}.log"
        argv, secrets = service_command(name, self.config, fields)
        process = ServiceProcess(name, argv, log_path=log_path, env={**self.env, **secrets}, cwd=ROOT)
        self.processes.append(process)
        if wait:
            if name == "router":
                wait_for_port(self.endpoint, 20, process)
            else:
                self.wait_up(process)
        return process

    def wait_up(self, process: ServiceProcess, timeout: float = 20) -> None:
        marker = f"{process.name} up for robot {self.id}"

        def up() -> bool:
            if not process.running():
                raise AssertionError(f"{process.name} exited with {process.popen.returncode}:\n{process.log_text()}")
            return marker in process.log_text()

        wait_until(up, timeout, f"{process.name} to announce itself")

    def argv(self, *args: str, wrapper: Sequence[str] = ()) -> list[str]:
        """``manami ARGS`` as a command line; ``wrapper`` goes before it (``ip netns exec NS``)."""
        return [*wrapper, sys.executable, "-m", "services.cli", *args]

    def manami(
        self, *args: str, timeout: float = 60, check: bool = True, wrapper: Sequence[str] = ()
    ) -> subprocess.CompletedProcess[str]:
        """Run ``manami ARGS`` with this robot's config; fails the test if it runs over ``timeout``."""
        command = list(args)
        if args and args[0] not in ("up", "sim"):
            command += ["--config", str(self.config)]
        result = subprocess.run(
            self.argv(*command, wrapper=wrapper),
            capture_output=True,
            text=True,
            timeout=timeout,
            env=self.env,
            cwd=ROOT,
        )
        if check and result.returncode != 0:
            raise AssertionError(
                f"manami {' '.join(args)} exited with {result.returncode}:\n{result.stdout}\n{result.stderr}"
            )
        return result

    def spawn(
        self, *args: str, name: str = "tool", wrapper: Sequence[str] = (), read_stdout: bool = True
    ) -> ServiceProcess:
        """Start ``manami ARGS`` (with this robot's config) as a background process the fixture owns.

        ``read_stdout``: its standard output is a pipe the test reads (``popen.communicate``); else it
        goes to the process's log, for a process that prints more than a pipe holds (a fast session).
        """
        process = ServiceProcess(
            name,
            self.argv(*args, "--config", str(self.config), wrapper=wrapper),
            log_path=self.logs / f"{name}.log",
            stdout=subprocess.PIPE if read_stdout else None,
            env=self.env,
            cwd=ROOT,
        )
        self.processes.append(process)
        return process

    def inject(self, script: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        path = self.folder / f"script-{time.monotonic_ns()}.toml"
        path.write_text(textwrap.dedent(script))
        return self.manami("inject", str(path), timeout=timeout)

    def steps(self, algorithm: str = "frac") -> list[StepRecord]:
        return logged_steps(self.data, algorithm)

    def stop_all(self) -> None:
        for process in reversed(self.processes):
            process.stop(timeout=5)

    def log_tails(self, lines: int = 40) -> str:
        """The last ``lines`` of each service's log (those it started, and those of a ``manami up`` it
        ran, in the data folder), for a failed test's report."""
        return log_tails(
            [*sorted(self.logs.glob("*.log")), *sorted((self.data / "logs").glob("*.log"))], self.folder, lines
        )


def paused_before(heard: str) -> int:
    """The step a pause heard in the learner's line ``heard`` ("control: pause ... during step N", or
    "before step N" between steps) holds back: the step under way completes, none begins after it."""
    match = re.search(r"(during|before) step (\d+)", heard)
    if match is None:
        raise AssertionError(f"no step named in {heard!r}")
    return int(match[2]) + (match[1] == "during")


def log_tails(paths: list[Path], folder: Path, lines: int = 40) -> str:
    """The last ``lines`` of each log in ``paths``, each headed by its path under ``folder``."""
    parts = []
    for path in paths:
        tail = path.read_text(errors="replace").splitlines()[-lines:]
        parts.append(f"----- {path.relative_to(folder)} (last {len(tail)} lines) -----\n" + "\n".join(tail))
    return "\n".join(parts)


@contextlib.contextmanager
def loopback_router(adminspace: bool = False) -> Iterator[str]:
    """A Zenoh router in this process on a free loopback port (multicast off); yields its endpoint.

    ``adminspace``: it answers ``@/**`` queries, among them ``@/<zid>/router/publisher/<key>`` for
    each publisher its clients have declared (what a subscriber's side can know of a publisher)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    extra = {"adminspace/enabled": True} if adminspace else None
    with open_session(BusSettings(mode="router", listen=(endpoint,)), extra):
        yield endpoint


#: a person's answers to one step: talk seconds, distance in cm, emotion
Answers = tuple[float, float, Emotion]


class BusRobots:
    """Robots' services played by a test over a real Zenoh session (a client of ``endpoint``).

    ``up``/``down`` declare and undeclare their liveliness tokens; ``actions``, ``requests`` and
    ``records`` are what the learner sent each robot; ``answer_step`` answers one step by hand (each
    actuator done, each sensor's request answered in its order), or with ``answers`` every action
    and request is answered at once, on Zenoh's thread, as the simulated services do.
    """

    def __init__(self, endpoint: str, answers: Answers | None = None) -> None:
        self.session = open_session(BusSettings(mode="client", connect=(endpoint,)))
        self.answers = answers
        self.actions: dict[str, list[ActionCommand]] = {}
        self.requests: dict[str, list[SenseRequest]] = {}
        self.records: dict[str, list[StepRecord]] = {}
        self._lock = threading.Lock()
        self._tokens: dict[tuple[str, str], zenoh.LivelinessToken] = {}
        self._subscribers = [
            self.session.declare_subscriber(key, zenoh.handlers.Callback(handler, indirect=False))
            for key, handler in (
                (keys.action("*"), self._on_action),
                (keys.sense("*", "*"), self._on_request),
                (keys.step("*"), self._on_record),
            )
        ]

    def up(self, robot: str, *services: str) -> None:
        """Their tokens appear (default: every service a step needs)."""
        for service in services or STEP_SERVICES:
            self._tokens[(robot, service)] = self.session.liveliness().declare_token(keys.alive(robot, service))

    def down(self, robot: str, *services: str) -> None:
        for service in services or STEP_SERVICES:
            self._tokens.pop((robot, service)).undeclare()

    def put(self, key: str, message: Any) -> None:
        self.session.put(key, encode(message), congestion_control=zenoh.CongestionControl.BLOCK)

    def heard(self, robot: str) -> tuple[list[ActionCommand], list[SenseRequest], list[StepRecord]]:
        """What the learner has sent ``robot`` so far: its actions, sense requests and records."""
        with self._lock:
            return (
                list(self.actions.get(robot, [])),
                list(self.requests.get(robot, [])),
                list(self.records.get(robot, [])),
            )

    def answer_step(
        self, robot: str, step: int, answers: Answers, early: Sequence[str] = (), timeout: float = 20
    ) -> StepRecord:
        """Answer ``robot``'s step ``step`` (its latest action) and return its record; sensors in
        ``early`` were answered before and must not be asked."""

        def latest_action() -> ActionCommand | None:
            actions = self.heard(robot)[0]
            return actions[-1] if actions and actions[-1].step == step else None

        action = wait_until(latest_action, timeout, "the action")
        for actuator in ACTUATORS:
            self.put(keys.done(robot, actuator), ActuatorDone(robot=robot, step=step, service=actuator))
        readings = self.readings(robot, step, answers)
        for sensor in SENSORS.names:
            if sensor in early:
                continue

            def requested(s: str = sensor) -> bool:
                return any(r.step == step and r.sensor == s for r in self.heard(robot)[1])

            wait_until(requested, timeout, f"the {sensor} request of step {step}")
            self.put(keys.reading(robot, sensor), readings[sensor])
        record: StepRecord = wait_until(
            lambda: next((r for r in self.heard(robot)[2] if r.step == step), None),
            timeout,
            f"the record of step {step}",
        )
        asked = {r.sensor for r in self.heard(robot)[1] if r.step == step}
        assert not asked & set(early), f"step {step} asked for {sorted(asked & set(early))}, answered early"
        assert (action.category, action.action.id) == (record.category, record.action)
        return record

    @staticmethod
    def readings(robot: str, step: int, answers: Answers) -> dict[str, Any]:
        talk, cm, emotion = answers
        return {
            "talk": TalkReading(robot=robot, step=step, seconds=talk),
            "distance": DistanceReading(robot=robot, step=step, cm=cm),
            "emotion": EmotionReading(robot=robot, step=step, emotion=emotion),
        }

    def _on_action(self, sample: zenoh.Sample) -> None:
        action = decode_checked(sample.payload.to_bytes(), ActionCommand)
        with self._lock:
            self.actions.setdefault(action.robot, []).append(action)
        if self.answers is not None:
            for actuator in ACTUATORS:
                self.put(
                    keys.done(action.robot, actuator),
                    ActuatorDone(robot=action.robot, step=action.step, service=actuator),
                )

    def _on_request(self, sample: zenoh.Sample) -> None:
        request = decode_checked(sample.payload.to_bytes(), SenseRequest)
        with self._lock:
            self.requests.setdefault(request.robot, []).append(request)
        if self.answers is not None:
            reading = self.readings(request.robot, request.step, self.answers)[request.sensor]
            self.put(keys.reading(request.robot, request.sensor), reading)

    def _on_record(self, sample: zenoh.Sample) -> None:
        record = decode_checked(sample.payload.to_bytes(), StepRecord)
        with self._lock:
            self.records.setdefault(record.robot, []).append(record)

    def close(self) -> None:
        for token in self._tokens.values():
            token.undeclare()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.session.close()

    def __enter__(self) -> BusRobots:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
