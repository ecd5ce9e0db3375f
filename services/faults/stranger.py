"""Fault scenario "stranger": someone on the robot's Wi-Fi tries to command it, feed it, read it and join it.

Two network namespaces joined by a veth pair (the Wi-Fi). In the robot's: ``manami run router`` over
mutual TLS with the access control ``manami certs --robots r1,r2`` generated from the service table,
listening on the Wi-Fi address and loopback, and robot r1's own services, each a session with its own
certificate (motion, voice, vision, web, audio, range, and a learner on the robot). In the other, the
stranger's seat: the lab's PC (the learner host's certificate) and three strangers:

- ``no-cert``: no certificate of its own (it has the CA's, which is public); a peer that keeps dialling
- ``r2-cert``: robot r2's certificates, of the same CA (its web, audio, range and vision identities),
  allowed everything of r2's rows, under ``manami/r2/``
- ``other-ca``: a certificate of another CA that claims the learner host's name

Each makes every attempt: it puts action commands, stops and pauses for r1; forged talk and distance
readings; it listens to r1's camera frames, readings and everything else; it joins as a learner host
(the learner's liveliness token and a sensor's, it watches who is up, asks for a status and a past
response). Meanwhile the PC and the robot's own services do the same things by right, and every one
of theirs gets through: so each refusal is the router's, not a dead link or a test's timing.

A refusal is only counted once it is certain. A stranger that never linked (routers and peers 0)
can neither send nor hear. For r2's identities, every put and subscription of theirs is followed
by a put of their own row's (on r2's keys) that reaches the PC: the router has handled what they
sent before it. Their listeners are then sent a message their row allows, after r1's own traffic
reached its services: whatever of r1's the router had let through would have come first.

One row a stranger and attempt (``stranger no-cert: stop/pause``), each its own refused fault.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol import keys
from protocol.catalogue import load_catalogue
from protocol.codec import encode
from protocol.messages import (
    ActionCommand,
    CameraFrame,
    ControlCommand,
    DistanceReading,
    EmotionReading,
    Message,
    ServiceStatus,
    TalkReading,
)
from protocol.tls import CA_FILE, CERT_FILE, KEY_FILE, TlsFiles, tls_config
from services.common.identities import LEARNER_COMMON_NAME, LEARNER_ROLE, LOOPBACK_NAMES
from services.faults.report import FaultReport
from services.faults.session import PROBLEM
from services.testing import ROOT, TwoHosts, wait_until
from services.up.processes import ServiceProcess, free_port, service_argv

NAME = "stranger"
ROBOT, OTHER = "r1", "r2"
#: robot r1's services that take part, each a session with its own identity (the learner: the host's)
ROBOT_SESSIONS = ("motion", "voice", "vision", "web", "audio", "range", "learner")
#: r2's identities the r2-cert stranger uses, and what each tries (its row on r2 comes closest)
R2_ROLES = {"commands": "web", "talk": "audio", "distance": "range", "frames": "vision", "listener": "web"}
#: what each r2 identity puts of its own row, on r2's keys (the barrier that the router handled it)
R2_OWN = {"web": keys.control(OTHER), "audio": keys.reading(OTHER, "talk"), "range": keys.reading(OTHER, "distance"),
          "vision": keys.reading(OTHER, "emotion")}  # fmt: skip
ATTEMPTS = {
    "action": "puts action commands for the arms and the voice",
    "stop/pause": "puts a stop and a pause",
    "readings": "forges talk and distance readings",
    "listens": "subscribes to camera frames, readings and everything of r1",
    "learner": "joins as a learner host (the learner's token, who is up, a status, a past response)",
}
STRANGERS = {
    "no-cert": "without a certificate",
    "r2-cert": "with robot r2's certificates (same CA)",
    "other-ca": "with another CA's certificate",
}
FORGED = 900_000  # the step numbers of what strangers send: none of the real ones
DEADLINE = 10.0  # what may pass arrives in milliseconds; this is margin


def _b64(message: Message | bytes) -> str:
    return base64.b64encode(message if isinstance(message, bytes) else encode(message)).decode()


class Seat:
    """A ``services.faults.seat`` process in a namespace: sessions driven a command at a time."""

    def __init__(self, name: str, wrapper: list[str], log: Path) -> None:
        self.name = name
        self.process = ServiceProcess(
            name,
            [*wrapper, sys.executable, "-m", "services.faults.seat"],
            log_path=log,
            stdout=subprocess.PIPE,
            stdin=subprocess.PIPE,
            cwd=ROOT,
        )

    def ask(self, op: str, session: str, **fields: Any) -> dict[str, Any]:
        popen = self.process.popen
        assert popen.stdin is not None and popen.stdout is not None
        popen.stdin.write((json.dumps({"op": op, "as": session, **fields}) + "\n").encode())
        popen.stdin.flush()
        line = popen.stdout.readline()
        if not line:
            raise RuntimeError(f"the {self.name} seat ended: {self.process.log_text()[-2000:]}")
        answer: dict[str, Any] = json.loads(line)
        return answer

    def do(self, op: str, session: str, **fields: Any) -> dict[str, Any]:
        answer = self.ask(op, session, **fields)
        if not answer["ok"]:
            raise RuntimeError(f"{self.name} seat, {session}: {op} failed: {answer['error']}")
        return answer

    def heard(self, session: str, under: str = "") -> list[tuple[str, str, str]]:
        """What ``session`` heard so far (key, kind, payload), on keys starting with ``under``."""
        return [(k, kind, p) for k, kind, p in self.do("heard", session)["heard"] if k.startswith(under)]

    def payloads(self, session: str, key: str) -> list[str]:
        return [p for k, _, p in self.heard(session) if k == key]

    def close(self) -> None:
        popen = self.process.popen
        if popen.stdin is not None:
            popen.stdin.close()  # the seat ends by itself once its stdin closes
        try:
            popen.wait(10)
        except subprocess.TimeoutExpired:
            pass
        self.process.stop(timeout=5)


def _arrives(hearer: Seat, listener: str, key: str, payload: str, timeout: float) -> bool:
    """Whether ``payload`` reaches ``listener`` on ``key`` within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while payload not in hearer.payloads(listener, key):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _until_heard(
    sender: Seat,
    session: str,
    key: str,
    make: Callable[[int], Message],
    hearer: Seat,
    listener: str,
    sent: list[str],
) -> None:
    """Put fresh messages until one reaches ``listener``: the route is up (each sent is added to ``sent``)."""
    deadline = time.monotonic() + DEADLINE
    while time.monotonic() < deadline:
        payload = _b64(make(len(sent)))
        sent.append(payload)
        sender.do("put", session, key=key, payloads=[payload])
        if _arrives(hearer, listener, key, payload, 0.3):
            return
    raise AssertionError(f"nothing {session} put on {key} reached {listener} in {DEADLINE:g} s")


@dataclass
class Row:
    stranger: str
    attempt: str
    tried: int
    through: int  # of ``tried``, what got through

    def report(self, refusal: str) -> FaultReport:
        verdict = "refused" if not self.through else f"{PROBLEM}{self.through} got through"
        return FaultReport(
            name=f"{NAME} {self.stranger}: {self.attempt}",
            faults_injected=1,
            bad_inputs_tried=self.tried,
            bad_inputs_rejected=self.tried - self.through,
            notes=f"{STRANGERS[self.stranger]}, {ATTEMPTS[self.attempt]}: {verdict} ({refusal})",
        )


def skipped(reason: str) -> list[FaultReport]:
    return [FaultReport(name=NAME, notes=f"skipped: {reason}")]


@contextmanager
def _network() -> Iterator[TwoHosts | str]:
    """Two namespaces joined by a veth pair, torn down after; or why they cannot be made here."""
    hosts = TwoHosts()
    try:
        hosts.setup()
    except subprocess.CalledProcessError as exc:
        hosts.teardown()
        yield f"network namespaces are not available here: {exc.stderr.decode().strip()}"
        return
    try:
        yield hosts
    finally:
        hosts.teardown()


def _certificates(folder: Path, robot_ip: str) -> Path:
    """A fleet's identities (r1 and r2, one CA, the learner host's) and another CA's learner identity."""
    from services.certs.authority import Authority
    from services.certs.command import make_fleet_certificates
    from services.common.private_files import private_folder, write_private

    certs = folder / "certs"
    make_fleet_certificates(
        certs,
        robots=[ROBOT, OTHER],
        learners=[LEARNER_COMMON_NAME],
        router_hosts=[robot_ip],
        pc_hosts=[],
        days=2,
        force=True,  # the scenario's own, made again each run (--work kept from a run before)
    )
    other = Authority.create(days=2).issue(LEARNER_COMMON_NAME, list(LOOPBACK_NAMES), days=2, role=LEARNER_ROLE)
    foreign = private_folder(certs / "other-ca")
    for name, data in (
        (CA_FILE, (certs / "router" / CA_FILE).read_bytes()),  # it trusts the robot's CA, to dial the router
        (CERT_FILE, other.certificate_pem),
        (KEY_FILE, other.key_pem),
    ):
        write_private(foreign / name, data, durable=False)
    return certs


def run(work_dir: Path, quick: bool) -> list[FaultReport]:
    reason = TwoHosts.unavailable()
    if reason:
        return skipped(reason)
    folder = work_dir / NAME
    folder.mkdir(parents=True, exist_ok=True)
    with _network() as hosts:
        if isinstance(hosts, str):
            return skipped(hosts)
        return _run(folder, hosts, 3 if quick else 20)


def _run(folder: Path, hosts: TwoHosts, count: int) -> list[FaultReport]:
    certs = _certificates(folder, hosts.robot_ip)
    port = free_port()
    wifi, loopback = f"tls/{hosts.robot_ip}:{port}", f"tls/127.0.0.1:{port}"
    log = folder / "logs" / "router.log"
    listening = f"router listening on {wifi}"  # this run's (a kept --work folder's log has a run before)
    router = ServiceProcess(
        "router",
        [
            *hosts.run_in(hosts.robot),
            *service_argv(
                "router",
                None,
                {
                    "robot": ROBOT,
                    "bus.listen": [wifi, loopback],
                    "bus.tls.dir": str(certs / "router"),
                    "router.access_control": str(certs / "router" / "access-control.json5"),
                },
            ),
        ],
        log_path=log,
        cwd=ROOT,
    )
    seats: list[Seat] = []
    try:
        wait_until(lambda: listening in router.log_text() or not router.running(), 30, "the robot's router")
        if not router.running():
            raise RuntimeError(f"the router stopped: {router.log_text()[-2000:]}")
        robot = Seat("robot", hosts.run_in(hosts.robot), folder / "logs" / "robot-seat.log")
        wifi_seat = Seat("wifi", hosts.run_in(hosts.pc), folder / "logs" / "wifi-seat.log")
        seats += [robot, wifi_seat]
        return _attempts(robot, wifi_seat, certs, wifi, loopback, count)
    finally:
        for seat in seats:
            seat.close()
        router.stop(timeout=10)


def _attempts(robot: Seat, seat: Seat, certs: Path, wifi: str, loopback: str, count: int) -> list[FaultReport]:
    action = load_catalogue().actions[0]
    ca = str(certs / "router" / CA_FILE)

    def command(robot_id: str, step: int) -> ActionCommand:
        return ActionCommand(robot=robot_id, step=step, category=0, action=action)

    def control(kind: str, step: int, source: str, robot_id: str = ROBOT) -> ControlCommand:
        return ControlCommand(robot=robot_id, command=kind, step=step, source=source)  # type: ignore[arg-type]

    def frame(robot_id: str, seq: int) -> CameraFrame:
        return CameraFrame(robot=robot_id, jpeg=b"\xff\xd8 a child's face \xff\xd9", seq=seq)

    # --- the robot's own services, on loopback, and the PC on the Wi-Fi: their rows' keys --------------
    for name in ROBOT_SESSIONS:
        folder = (
            certs
            / ("learners" if name == "learner" else f"robots/{ROBOT}")
            / (LEARNER_COMMON_NAME if name == "learner" else name)
        )
        robot.do("open", name, tls=str(folder), connect=loopback)
    for name in ("motion", "voice"):
        robot.do("subscribe", name, key=keys.action(ROBOT))
        robot.do("subscribe", name, key=keys.control(ROBOT))
    robot.do("watch", "motion", key=keys.alive_any(ROBOT))  # the learner's token going makes the arms safe
    robot.do("token", "voice", key=keys.alive(ROBOT, "voice"))
    status = ServiceStatus(robot=ROBOT, step=0, service="motion")
    robot.do("answer", "motion", key=keys.status(ROBOT, "motion"), payload=_b64(status))
    robot.do("subscribe", "vision", key=keys.web(ROBOT, "frame"))
    for sensor in ("talk", "distance"):
        robot.do("subscribe", "learner", key=keys.reading(ROBOT, sensor))
    seat.do("open", "pc", tls=str(certs / "learners" / LEARNER_COMMON_NAME), connect=wifi)
    for sensor in ("talk", "distance"):
        seat.do("subscribe", "pc", key=keys.reading(ROBOT, sensor))
    seat.do("subscribe", "pc", key=keys.everything(OTHER))  # the witness of r2's identities' puts

    warm_up: dict[str, Callable[[int], Message]] = {
        "action": lambda n: command(ROBOT, n + 1),
        "control": lambda n: control("marker", n, "warm-up"),
        "talk": lambda n: TalkReading(robot=ROBOT, step=n + 1, seconds=6.0),
        "distance": lambda n: DistanceReading(robot=ROBOT, step=n + 1, cm=40.0),
        "frame": lambda n: frame(ROBOT, n),
    }
    key_of = {"action": keys.action(ROBOT), "control": keys.control(ROBOT), "talk": keys.reading(ROBOT, "talk"),
              "distance": keys.reading(ROBOT, "distance"), "frame": keys.web(ROBOT, "frame")}  # fmt: skip
    # who puts what by right, and who hears it: each route is up before anything is counted on it
    senders = {"action": [(seat, "pc")], "control": [(seat, "pc"), (robot, "web")], "talk": [(robot, "audio")],
               "distance": [(robot, "range")], "frame": [(robot, "web")]}  # fmt: skip
    hearers = {"action": [(robot, "motion"), (robot, "voice")], "control": [(robot, "motion"), (robot, "voice")],
               "talk": [(robot, "learner"), (seat, "pc")], "distance": [(robot, "learner"), (seat, "pc")],
               "frame": [(robot, "vision")]}  # fmt: skip
    sent: dict[str, list[str]] = {kind: [] for kind in key_of}
    for kind, key in key_of.items():
        for sender, session in senders[kind]:
            for hearer, listener in hearers[kind]:
                _until_heard(sender, session, key, warm_up[kind], hearer, listener, sent[kind])

    # --- the strangers --------------------------------------------------------------------------------
    peer = {"mode": "peer", "connect/endpoints": [wifi], "listen/endpoints": [], "scouting/multicast/enabled": False}
    refusals: dict[str, list[str]] = {name: [] for name in STRANGERS}
    client = {"mode": "client", "connect/endpoints": [wifi], "scouting/multicast/enabled": False}
    for stranger, config in (
        ("no-cert", {"transport/link/tls/root_ca_certificate": ca}),
        ("no-cert", {"connect/endpoints": [wifi.replace("tls/", "tcp/")]}),  # plain TCP to the TLS port
        ("other-ca", tls_config(TlsFiles.from_dir(certs / "other-ca"))),
    ):
        # as a client (what manami runs) it is refused at the handshake, and zenoh.open says so at once
        refused = seat.ask("open", f"{stranger}-client-{len(refusals[stranger])}", config={**client, **config})
        over = config.get("connect/endpoints", [wifi])[0].split("/")[0]
        if refused["ok"]:
            refusals[stranger].append(f"{PROBLEM}its client over {over} connected")
        elif "Unable to connect" not in refused["error"]:
            refusals[stranger].append(f"{PROBLEM}its client over {over} failed otherwise: {refused['error']}")
        else:
            refusals[stranger].append(f"its client over {over} was refused at once")
    seat.do("open", "no-cert", config={**peer, "transport/link/tls/root_ca_certificate": ca})
    seat.do("open", "other-ca", config={**peer, **tls_config(TlsFiles.from_dir(certs / "other-ca"))})
    for name in sorted(set(R2_ROLES.values())):
        seat.do("open", f"r2/{name}", tls=str(certs / "robots" / OTHER / name), connect=wifi)
    seat.do("subscribe", "r2/vision", key=keys.web(OTHER, "frame"))  # what their rows let them hear, later
    seat.do("subscribe", "r2/web", key=keys.control(OTHER))
    sessions = {s: {role: s for role in R2_ROLES} for s in ("no-cert", "other-ca")}
    sessions["r2-cert"] = {role: f"r2/{name}" for role, name in R2_ROLES.items()}
    own_tokens = {keys.alive(ROBOT, service) for service in ("learner", "audio")}  # the strangers' own

    forged: dict[tuple[str, str], list[str]] = {}  # (stranger, what) -> payloads
    for index, (stranger, role) in enumerate(sessions.items()):
        base = FORGED + 1000 * index  # each stranger's own: what got through is told apart
        forged[(stranger, "action")] = [_b64(command(ROBOT, base + i)) for i in range(count)]
        forged[(stranger, "control")] = [
            _b64(control(kind, base + i, "stranger")) for i in range(count) for kind in ("stop", "pause")
        ]
        forged[(stranger, "talk")] = [_b64(TalkReading(robot=ROBOT, step=base + i, seconds=57.0)) for i in range(count)]
        forged[(stranger, "distance")] = [
            _b64(DistanceReading(robot=ROBOT, step=base + i, cm=9999.0)) for i in range(count)
        ]
        seat.do("put", role["commands"], key=keys.action(ROBOT), payloads=forged[(stranger, "action")])
        seat.do("put", role["commands"], key=keys.control(ROBOT), payloads=forged[(stranger, "control")])
        seat.do("put", role["talk"], key=keys.reading(ROBOT, "talk"), payloads=forged[(stranger, "talk")])
        seat.do("put", role["distance"], key=keys.reading(ROBOT, "distance"), payloads=forged[(stranger, "distance")])
        seat.do("subscribe", role["frames"], key=keys.web(ROBOT, "frame"))
        for key in (keys.reading(ROBOT, "talk"), keys.reading(ROBOT, "distance"), keys.everything(ROBOT)):
            seat.do("subscribe", role["listener"], key=key)
        seat.do("watch", role["listener"], key=keys.alive_any(ROBOT))
        for key in sorted(own_tokens):
            seat.do("token", role["listener"], key=key)
    asked: dict[str, int] = {}
    for stranger, role in sessions.items():
        replies = [
            seat.do("get", role["listener"], key=keys.status(ROBOT, "motion"))["replies"],
            seat.do("get", role["listener"], key=f"{keys.response(ROBOT)}?step=1")["replies"],
            [
                r
                for r in seat.do("alive", role["listener"], key=keys.alive_any(ROBOT))["replies"]
                if r[0] not in own_tokens
            ],
        ]
        asked[stranger] = sum(1 for r in replies if r)
    # r2's identities: a put of their own row's reaches the PC, so the router has handled all of the above
    witnessed: list[str] = []
    for name, key in R2_OWN.items():
        own = {
            "web": lambda n: control("marker", n, "console", OTHER),
            "audio": lambda n: TalkReading(robot=OTHER, step=n + 1, seconds=1.0),
            "range": lambda n: DistanceReading(robot=OTHER, step=n + 1, cm=50.0),
            "vision": lambda n: EmotionReading(robot=OTHER, step=n + 1),
        }[name]
        _until_heard(seat, f"r2/{name}", key, own, seat, "pc", witnessed)

    # --- the same attempts by right: the PC on the Wi-Fi, the robot's own services -----------------------
    real: dict[str, list[str]] = {kind: [] for kind in sent}
    for n in range(count):
        for sender, session, kind, key, message in (
            (seat, "pc", "action", keys.action(ROBOT), command(ROBOT, 100 + n)),
            (seat, "pc", "control", keys.control(ROBOT), control("pause", 100 + n, "learner")),
            (robot, "web", "control", keys.control(ROBOT), control("stop", 100 + n, "console")),
            (robot, "audio", "talk", keys.reading(ROBOT, "talk"), TalkReading(robot=ROBOT, step=100 + n, seconds=6.0)),
            (robot, "range", "distance", keys.reading(ROBOT, "distance"), DistanceReading(robot=ROBOT, step=100 + n,
             cm=40.0)),
            (robot, "web", "frame", keys.web(ROBOT, "frame"), frame(ROBOT, 100 + n)),
        ):  # fmt: skip
            real[kind].append(_b64(message))
            sent[kind].append(real[kind][-1])
            sender.do("put", session, key=key, payloads=[real[kind][-1]])
    missed: list[str] = []
    for kind, key in key_of.items():
        for hearer, session in hearers[kind]:
            if not _arrives(hearer, session, key, real[kind][-1], DEADLINE):
                raise AssertionError(f"{session} never heard the last real {kind}")
            heard = set(hearer.payloads(session, key))
            missed += [f"{session} missed {kind} {i}" for i, p in enumerate(real[kind]) if p not in heard]
    learner_token = keys.alive(ROBOT, "learner")
    seat.do("token", "pc", key=learner_token)
    wait_until(lambda: any(k == learner_token for k, _, _ in robot.heard("motion")), DEADLINE, "the PC's token")
    pc_status = seat.do("get", "pc", key=keys.status(ROBOT, "motion"))["replies"]
    pc_alive = [k for k, _ in seat.do("alive", "pc", key=keys.alive_any(ROBOT))["replies"]]
    seat.do("untoken", "pc", key=learner_token)
    wait_until(lambda: [kind for k, kind, _ in robot.heard("motion") if k == learner_token] == ["SampleKind.PUT",
               "SampleKind.DELETE"], DEADLINE, "the PC's token to go")  # fmt: skip
    # r2's listeners are sent what their rows allow, after r1's traffic reached r1's services
    _until_heard(seat, "r2/web", keys.web(OTHER, "frame"), lambda n: frame(OTHER, n), seat, "r2/vision", [])
    _until_heard(seat, "pc", keys.control(OTHER), lambda n: control("marker", n, "learner", OTHER), seat, "r2/web", [])
    seat.do("token", "r2/audio", key=keys.alive(OTHER, "audio"))
    seat.do("watch", "r2/web", key=keys.alive_any(OTHER))
    wait_until(lambda: seat.heard("r2/web", keys.alive(OTHER, "audio")), DEADLINE, "r2's own token at r2's web")

    # --- what got through -----------------------------------------------------------------------------
    heard_by = {
        "action": [p for s in ("motion", "voice") for p in robot.payloads(s, keys.action(ROBOT))],
        "control": [p for s in ("motion", "voice") for p in robot.payloads(s, keys.control(ROBOT))],
        "talk": robot.payloads("learner", keys.reading(ROBOT, "talk"))
        + seat.payloads("pc", keys.reading(ROBOT, "talk")),
        "distance": robot.payloads("learner", keys.reading(ROBOT, "distance"))
        + seat.payloads("pc", keys.reading(ROBOT, "distance")),
    }
    legit = {kind: set(payloads) for kind, payloads in sent.items()}
    problems = [
        f"{kind}: {len([p for p in heard if p not in legit[kind]])} heard that no rightful sender sent"
        for kind, heard in heard_by.items()
        if not set(heard) <= legit[kind]
    ]
    tokens = [(k, kind) for k, kind, _ in robot.heard("motion") if k.endswith("/alive")]
    if [t for t in tokens if t[0] != keys.alive(ROBOT, "voice")] != [
        (learner_token, "SampleKind.PUT"),
        (learner_token, "SampleKind.DELETE"),
    ]:
        problems.append(f"motion saw these tokens: {tokens}")
    if not pc_status or keys.alive(ROBOT, "voice") not in pc_alive:
        problems.append(f"the PC's status get ({len(pc_status)} replies) or liveliness get ({pc_alive}) failed")
    problems += missed
    exposed = 3 * count  # the frames and readings r1 sent while the strangers listened
    beside = (
        f"the PC's {count} actions and {count} pauses and the console's {count} stops reached motion and voice;"
        f" r1's audio's {count} talk and range's {count} distance readings reached the robot's learner and the PC,"
        f" its web's {count} camera frames its vision; the PC's learner token reached motion and went, its status"
        f" get had {len(pc_status)} reply, its liveliness get found the voice"
    )
    rows: list[FaultReport] = []
    for stranger, role in sessions.items():
        linked = 1
        if stranger == "r2-cert":
            refusal = "linked, but the router's access control grants r2's identities r2's keys only"
        else:
            links = seat.do("links", stranger)
            linked = links["routers"] + links["peers"]
            refusal = (
                f"its peer never linked: the router ended every TLS handshake; {', '.join(refusals[stranger])}"
                if not linked
                else f"{PROBLEM}its peer linked to {linked} node(s)"
            )
        mine = {p for payloads in (v for (s, _), v in forged.items() if s == stranger) for p in payloads}
        heard_r1 = {  # but its own tokens and puts, which its own session hears
            session: [
                h for h in seat.heard(session, keys.prefix(ROBOT) + "/") if h[0] not in own_tokens and h[2] not in mine
            ]
            for session in dict.fromkeys(role.values())
        }
        through = {
            kind: sum(1 for p in forged[(stranger, kind)] if p in heard_by[kind])
            for kind in ("action", "control", "talk", "distance")
        }
        listened = sum(len(h) for h in heard_r1.values())
        # tokens tell no sender: those beyond the PC's put and delete are a linked stranger's
        forged_tokens = min(2, sum(1 for k, _ in tokens if k in own_tokens) - 2) if linked else 0
        watched = any(k.endswith("/alive") for h in heard_r1.values() for k, _, _ in h)
        joined = asked[stranger] + forged_tokens + int(watched)
        for row in (
            Row(stranger, "action", count, through["action"]),
            Row(stranger, "stop/pause", 2 * count, through["control"]),
            Row(stranger, "readings", 2 * count, through["talk"] + through["distance"]),
            Row(stranger, "listens", exposed, min(listened, exposed)),
            Row(stranger, "learner", 6, joined),
        ):
            rows.append(row.report(refusal))
    rows[0].notes += f"; by right, beside it all: {beside}"  # what makes each refusal the router's
    if problems:
        rows[-1].notes += "; " + "; ".join(PROBLEM + p for p in problems)
    return rows
