"""The real robot over mutual TLS with the ACL made from the service table, end to end.

Real processes with certificates made at test time: ``manami run router`` (TLS and the ACL), the six
robot services each as its own identity, ``manami run learner`` as the learner identity, and an
intruder (``manami inject``) with a certificate of the same CA under another CN, forging action
commands, readings, done reports and the participant's responses the whole time the learner runs.
The session must be the learner's own: every step whole and its readings the simulated person's,
and motion and voice must have received exactly one action command a step. An absence is only
asserted after a control message on the same path has arrived.
"""

from __future__ import annotations

import json
import signal
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import zenoh

from protocol import keys
from protocol.bus import BusSettings, Counters, fetch, open_session
from protocol.catalogue import load_catalogue
from protocol.messages import ParticipantResponse, ServiceStatus
from protocol.steplog import read_steps
from protocol.tls import TlsSettings
from services.learner.algorithms import FracQLearning
from services.learner.persistence import load_learner
from services.learner.replay import replay
from services.testing import TestRobot, wait_until

from tests.security.conftest import ROBOT

if TYPE_CHECKING:
    from tests.security.conftest import Pki  # the pki fixture's type

pytestmark = [pytest.mark.slow, pytest.mark.process]

STEPS = 8
ROBOT_SERVICES = ("audio", "range", "vision", "motion", "voice", "participant")
#: the simulated person talks in 3 s windows, 12 s at most, and stands within about 2 m:
#: a talk of 57 s or a distance of 9999 cm in the log could only be the intruder's
FORGED_TALK, FORGED_CM = 57.0, 9999.0
FORGERY_SECONDS, FORGERY_INTERVAL = 60.0, 0.05


def identity(folder: Path) -> dict[str, str]:
    """``TestRobot.start`` overrides that make a process ``folder``'s identity."""
    return {"bus__tls__dir": str(folder)}


def set_identity(folder: Path | str) -> list[str]:
    return ["--set", f"bus.tls.dir={json.dumps(str(folder))}"]


def forgery_script(robot: str, steps: int) -> str:
    """Forged messages of every kind the learner or the sensors would act on, for each step in turn."""
    action = load_catalogue().actions[0]
    entries = []
    for tick in range(int(FORGERY_SECONDS / FORGERY_INTERVAL)):
        at, step = round(tick * FORGERY_INTERVAL, 3), tick % steps + 1
        entries.append(f"""
            [[message]]
            at = {at}
            key = "learner/action"
            type = "action"
            step = {step}
            category = 0
            action = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}", motion = "{action.motion}" }}

            [[message]]
            at = {at}
            key = "audio/talk"
            type = "talk"
            step = {step}
            seconds = {FORGED_TALK}

            [[message]]
            at = {at}
            key = "range/distance"
            type = "distance"
            step = {step}
            cm = {FORGED_CM}

            [[message]]
            at = {at}
            key = "motion/done"
            type = "done"
            step = {step}
            service = "motion"

            [[message]]
            at = {at}
            key = "participant/response"
            type = "response"
            step = {step}
            action = "{action.id}"
            talk_seconds = {FORGED_TALK}
            distance_cm = {FORGED_CM}
            emotion = "fear"
            engagement = 0.0
            """)
    return 'alive = ["learner", "motion"]\nhold = 0\n' + "".join(textwrap.dedent(e) for e in entries)


class TlsRobot:
    """A robot whose router speaks mutual TLS only, each of its services running as its own identity."""

    def __init__(self, folder: Path, pki: Pki) -> None:
        self.pki = pki
        self.robot = TestRobot(folder, protocol="tls", robot=ROBOT)
        self.robot.start("router", **identity(pki.service("router")))
        services = [self.robot.start(name, wait=False, **identity(pki.service(name))) for name in ROBOT_SERVICES]
        for process in services:
            self.robot.wait_up(process)

    def session(self, folder: Path | None) -> zenoh.Session:
        """A client session of the router with the identity in ``folder`` (None: no certificate)."""
        tls = TlsSettings(dir=str(folder)) if folder is not None else TlsSettings()
        return open_session(BusSettings(mode="client", connect=(self.robot.endpoint,), tls=tls))

    def status(self, service: str, folder: Path) -> ServiceStatus | None:
        with self.session(folder) as session:
            return fetch(session, keys.status(self.robot.id, service), ServiceStatus, "", 2.0, Counters())

    def action_commands_received(self, service: str) -> int:
        status = self.status(service, self.pki.learner)
        assert status is not None, f"{service} did not answer its status query"
        return status.received.get(keys.action(self.robot.id), 0)


@pytest.fixture(scope="module")
def tls_robot(tmp_path_factory: pytest.TempPathFactory, pki: Pki) -> Iterator[TlsRobot]:
    robot = TlsRobot(tmp_path_factory.mktemp("tls-robot"), pki)
    try:
        yield robot
    finally:
        robot.robot.stop_all()


@pytest.fixture(scope="module")
def session_under_attack(tls_robot: TlsRobot) -> dict[str, Any]:
    """The learner runs STEPS steps while the intruder forges messages; then a learner-identity control."""
    robot, pki = tls_robot.robot, tls_robot.pki
    script = robot.folder / "forgeries.toml"
    script.write_text(forgery_script(robot.id, STEPS))
    intruder = robot.spawn("inject", str(script), "--match-timeout", "0", *set_identity(pki.intruder), name="intruder")
    # the intruder is connected (TLS accepts its certificate) and sending
    wait_until(
        lambda: "joined the bus" in intruder.log_text() or not intruder.running(), 20, "the intruder to start sending"
    )
    assert intruder.running(), f"the intruder could not connect:\n{intruder.log_text()}"
    learner = robot.start(
        "learner",
        wait=False,
        **identity(pki.learner),
        learner__steps=STEPS,
        learner__step_interval=0.1,
        learner__wait_for=list(ROBOT_SERVICES),
    )
    assert learner.popen.wait(60) == 0, learner.log_text()
    forging_throughout = intruder.running()
    intruder.signal(signal.SIGTERM)
    intruder.popen.wait(10)
    counts = {service: tls_robot.action_commands_received(service) for service in ("motion", "voice", "participant")}
    # control: one action command from the learner's identity, through a process on the same path
    control = robot.folder / "control.toml"
    action = load_catalogue().actions[1]
    control.write_text(
        textwrap.dedent(f"""
        [[message]]
        at = 0.0
        key = "learner/action"
        type = "action"
        step = {STEPS + 1}
        category = 1
        action = {{ id = "{action.id}", category = "{action.category}", words = "{action.words}", motion = "{action.motion}" }}
        """)
    )
    robot.manami("inject", str(control), *set_identity(pki.learner))
    wait_until(
        lambda: tls_robot.action_commands_received("motion") > counts["motion"],
        10,
        "the learner identity's control command to reach motion",
    )
    return {
        "steps": list(read_steps(robot.data / "steps-frac.jsonl")),
        "data": robot.data,
        "learner_log": learner.log_text(),
        "forging_throughout": forging_throughout,
        "intruder_log": intruder.log_text(),
        "action_commands": counts,
    }


@pytest.mark.process
def test_the_learner_completes_its_session_over_tls(session_under_attack):
    steps = session_under_attack["steps"]
    assert [s.step for s in steps] == list(range(1, STEPS + 1))  # whole: each step once, in order
    assert [s.degraded_sensors for s in steps] == [()] * STEPS  # every sensor answered every step
    assert f"learner stopped after {STEPS} steps" in session_under_attack["learner_log"]
    # the log and the saved state belong together: a fresh learner fed the log reaches that state
    saved = load_learner(session_under_attack["data"] / "learner-frac.json")
    replayed = replay(steps, FracQLearning(seed=0))
    assert (replayed.step, replayed.state, replayed.q.tolist()) == (saved.step, saved.state, saved.q.tolist())


@pytest.mark.process
def test_the_intruder_moves_nothing_and_forges_no_reading(session_under_attack):
    assert session_under_attack["forging_throughout"], "the intruder stopped before the learner's session ended"
    # motion, voice and the participant acted on the learner's commands only: one a step
    assert session_under_attack["action_commands"] == {"motion": STEPS, "voice": STEPS, "participant": STEPS}
    steps = session_under_attack["steps"]
    assert all(s.talk_seconds <= 12 and s.talk_seconds % 3 == 0 for s in steps), [s.talk_seconds for s in steps]
    assert all(s.distance_cm < FORGED_CM for s in steps)


def test_each_identity_may_ask_only_what_it_needs(tls_robot: TlsRobot, session_under_attack):
    """Status: the learner host's identity (``manami status`` runs there), not a service's; the
    participant's recall: a sensor's only (its row asks for it)."""
    robot, pki = tls_robot.robot, tls_robot.pki
    assert tls_robot.status("participant", pki.learner) is not None
    assert tls_robot.status("motion", pki.service("voice")) is None
    assert tls_robot.status("motion", pki.intruder) is None
    recall: dict[str, ParticipantResponse | None] = {}
    for name, folder in (("vision", pki.service("vision")), ("learner", pki.learner), ("intruder", pki.intruder)):
        with tls_robot.session(folder) as session:
            recall[name] = fetch(session, keys.response(robot.id), ParticipantResponse, "step=1", 1.0, Counters())
    assert recall["vision"] is not None and recall["vision"].step == 1
    assert recall["learner"] is None and recall["intruder"] is None


@pytest.mark.parametrize("how", ["no certificate", "plain tcp"])
@pytest.mark.process
def test_a_client_without_a_certificate_cannot_connect(how: str, tls_robot: TlsRobot):
    robot = tls_robot.robot
    endpoint = robot.endpoint if how == "no certificate" else robot.endpoint.replace("tls/", "tcp/")
    refused = robot.manami(
        "status", "motion", "--set", f"bus.connect=[{json.dumps(endpoint)}]", check=False, timeout=30
    )
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "manami status: cannot join the bus" in refused.stderr
    assert refused.stdout == ""


@pytest.mark.process
def test_manami_up_with_tls_runs_the_robot_with_both_identities(tmp_path: Path, pki: Pki):
    """--tls takes the folder `manami certs --out` made: robot/<service>/ for the router and each of the
    robot's services, pc/ for the learner; a plain-TCP router endpoint with it is refused before anything
    starts."""
    robot = TestRobot(tmp_path, protocol="tls", robot=ROBOT)
    try:
        certs = pki.robot.parent
        refused = robot.manami(
            "up",
            "--config",
            str(robot.config),
            "--tls",
            str(certs),
            "--steps",
            "3",
            "--listen",
            robot.endpoint.replace("tls/", "tcp/"),
            check=False,
        )
        assert refused.returncode == 2 and "router.listen (--listen): 'tcp/127.0.0.1:" in refused.stderr
        assert not (robot.data / "logs").exists()
        result = robot.manami(
            "up",
            "--config",
            str(robot.config),
            "--tls",
            str(certs),
            "--steps",
            "5",
            "--listen",
            robot.endpoint,
            timeout=90,
        )
        assert sum(line.startswith("step ") for line in result.stdout.splitlines()) == 5, result.stdout
        steps = robot.steps()
        assert [s.step for s in steps] == [1, 2, 3, 4, 5] and not any(s.degraded for s in steps)
        # the ACL let the learner's action commands through, so it ran as the learner identity (pc/)
        assert "mutual TLS, access control of" in (robot.data / "logs" / "router.log").read_text()
    finally:
        robot.stop_all()
