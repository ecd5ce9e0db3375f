"""The dataflow of the service table (protocol/services.py): whole, drawn, the source of what is derived
from it, and what a real session does."""

from __future__ import annotations

import ast
import json
import struct
import threading
from typing import Any

import pytest
import zenoh

from protocol import keys, services
from protocol.bus import BusSettings, open_session
from protocol.codec import decode_checked
from protocol.messages import (
    ActionCommand,
    ActuatorDone,
    DistanceReading,
    EmotionReading,
    ParticipantResponse,
    SenseRequest,
    ServiceStatus,
    TalkReading,
)
from protocol.services import BUS, SERVICES, Flow, ServiceSpec, launch_order, listeners, matches, publishers
from services.certs.acl import LEARNER_HOST_ROWS, ROBOT_IDENTITIES, access_control
from services.common.identities import service_common_name
from services.faults.hostile import LISTENED
from services.learner.host import subscriptions
from services.testing import ROOT, TestRobot, wait_until
from services.tools.dataflow import REGENERATE, mermaid, page
from services.up.launcher import ORDER
from services.up.processes import free_port


def concrete(flows: tuple[Flow, ...]) -> list[Flow]:
    return [f for f in flows if not f.wildcard]


# --- the table is whole ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "flow"), [(s, f) for s in BUS for f in concrete(s.subscribes)], ids=lambda x: getattr(x, "key", "")
)
def test_every_key_heard_has_a_publisher_of_its_type(spec: ServiceSpec, flow: Flow) -> None:
    found = publishers(flow.key, BUS)
    assert found, f"{spec.name} hears {flow.key}, which nobody puts on"
    for publisher in found:
        (put,) = [f for f in publisher.publishes if f.key == flow.key]
        assert put.message is flow.message, (
            f"{publisher.name} puts {put.message} on {flow.key}, {spec.name} hears {flow.message}"
        )


@pytest.mark.parametrize(
    ("spec", "flow"), [(s, f) for s in BUS for f in concrete(s.publishes)], ids=lambda x: getattr(x, "key", "")
)
def test_every_key_put_is_heard_or_says_who_hears_it(spec: ServiceSpec, flow: Flow) -> None:
    assert listeners(flow.key, BUS) or flow.note, (
        f"{spec.name} puts on {flow.key}: nobody hears it and no note says who"
    )


def test_every_get_is_answered_and_every_token_watched_is_held() -> None:
    answered = [f.key for s in BUS for f in s.answers]
    held = [f.key for s in BUS for f in concrete(s.tokens)]
    for spec in BUS:
        for flow in spec.asks:
            assert any(matches(flow.key, key) for key in answered), f"{spec.name} asks {flow.key}: nobody answers"
        for flow in spec.watches:
            assert any(matches(flow.key, key) for key in held), f"{spec.name} watches {flow.key}: no token"
    # every service but the router is up and answers its status, under its own prefix
    for spec in SERVICES[1:]:
        assert services.alive_key(spec.name) in held and services.status_key(spec.name) in answered


def test_each_key_is_owned_by_its_first_segment() -> None:
    """The scheme access control goes by: a service puts only under its own prefix, but the console's
    controls and the avatar page's token (and a tool's keys, which run with the PC's identity)."""
    foreign = {s.name: [f.key for f in services.foreign_keys(s)] for s in SERVICES if services.foreign_keys(s)}
    assert foreign == {"web": ["control/command", "avatar/alive"]}


def test_key_expressions_match_as_zenoh_does() -> None:
    assert matches("**", "learner/step") and matches("*/alive", "avatar/alive")
    assert not matches("*/alive", "learner/sense/talk") and matches("learner/**", "learner/sense/talk")
    assert matches("learner/**", "learner") and not matches("*/status", "status")


def test_protocol_services_imports_only_the_contract() -> None:
    tree = ast.parse((ROOT / "protocol" / "services.py").read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert {
        m
        for m in imported
        if m and not m.startswith(("protocol", "__future__", "collections", "dataclasses", "typing"))
    } == set()


# --- the graph --------------------------------------------------------------------------------------
def test_the_docs_page_is_the_tables() -> None:
    assert (ROOT / "docs" / "dataflow.md").read_text(encoding="utf-8") == page(), f"run `{REGENERATE}`"


def test_the_graph_has_an_arrow_for_each_publisher_and_listener() -> None:
    graph = mermaid()
    assert graph.startswith("flowchart LR\n")
    for line in (
        's_learner -->|"learner/action<br>learner/step<br>learner/tables"| s_web',
        's_web -.->|"get learner/tables"| s_learner',
        's_learner -->|"learner/sense/talk"| s_audio',
        's_participant -->|"participant/response"| s_vision',
        's_audio -->|"audio/talk"| s_learner',
        's_web -.->|"web/audio"| s_audio',  # the browser body only: dashed
        's_motion -.->|"motion/cue"| s_web',
        's_foxglove -->|"control/command"| s_learner',
        's_vision -.->|"get participant/response"| s_participant',
    ):
        assert f"  {line}\n" in graph, line
    # an arrow per (publisher, listener, solid or dashed): 23 pairs among the services (audio, range, vision,
    # motion, voice: 1 each to the learner; motion and voice: their cues to web; participant: 3 sensors;
    # web: the page's 3 keys to 5 back-ends and controls to 3; learner: 7 listeners), Foxglove's controls to 4
    pairs = {(p.name, s.name) for p in BUS for f in concrete(p.publishes) for s in listeners(f.key, BUS) if s is not p}
    assert len(pairs) == 27
    # web to motion and to voice twice: the page's done reports dashed, the console's controls solid
    # and the gets: the three sensors' of the participant's responses, web's of the learner's tables
    assert graph.count("->|") == len(pairs) + 2 + 3 + 1


# --- what is derived from it, as it was written by hand before ----------------------------------------
SERVICES_ORDER = ("router", "audio", "range", "vision", "motion", "voice", "participant", "web", "learner")


def test_the_launch_order_is_the_dataflows() -> None:
    assert ORDER == SERVICES_ORDER == launch_order(SERVICES) == services.SERVICE_NAMES
    # the learner listed first still starts after everyone who hears it, and the router first
    assert launch_order((SERVICES[-1], *SERVICES[:-1])) == SERVICES_ORDER
    waiting = ServiceSpec("web", "web", "m", awaits_listeners=True, publishes=(Flow("web/x"),))
    listening = ServiceSpec("learner", "learner", "m", subscribes=(Flow("web/x"),))
    assert launch_order((waiting, listening)) == ("learner", "web")
    a = ServiceSpec(
        "learner", "learner", "m", awaits_listeners=True, publishes=(Flow("a/b"),), subscribes=(Flow("c/d"),)
    )
    b = ServiceSpec("web", "web", "m", awaits_listeners=True, publishes=(Flow("c/d"),), subscribes=(Flow("a/b"),))
    with pytest.raises(ValueError, match=r"wait for each other: \['learner', 'web'\]"):
        launch_order((a, b))


def test_the_learners_subscriptions_are_its_row() -> None:
    assert subscriptions("r1") == [
        ("manami/r1/audio/talk", TalkReading),
        ("manami/r1/range/distance", DistanceReading),
        ("manami/r1/vision/emotion", EmotionReading),
        ("manami/r1/motion/done", ActuatorDone),
        ("manami/r1/voice/done", ActuatorDone),
    ]


def test_the_hostile_scenarios_targets_are_what_the_robot_hears() -> None:
    assert LISTENED == {
        "audio/talk": (TalkReading, ("learner",)),
        "range/distance": (DistanceReading, ("learner",)),
        "vision/emotion": (EmotionReading, ("learner",)),
        "motion/done": (ActuatorDone, ("learner",)),
        "voice/done": (ActuatorDone, ("learner",)),
        "learner/sense/talk": (SenseRequest, ("audio",)),
        "learner/sense/distance": (SenseRequest, ("range",)),
        "learner/sense/emotion": (SenseRequest, ("vision",)),
        "participant/response": (ParticipantResponse, ("audio", "range", "vision")),
        "learner/action": (ActionCommand, ("motion", "voice", "participant")),
    }


def refused(acl: dict[str, Any], common_name: str, spec: ServiceSpec, robot: str = "r1") -> set[tuple[str, str, str]]:
    """What of ``spec.rights()`` the router's ingress rules refuse an identity named ``common_name``:
    (service, message, key) for each message and key no allowing rule of its policies covers."""
    return {
        (spec.name, message, key)
        for message, relative in spec.rights().items()
        for key in relative
        if not allows(acl, common_name, "ingress", message, keys.at(robot, key))
    }


def allows(acl: dict[str, Any], common_name: str, flow: str, message: str, key: str) -> bool:
    """Whether an allowing rule of the policies of ``common_name`` covers ``message`` on ``key`` (as
    zenoh does: the rule's key expression includes the message's)."""
    subjects = {s["id"] for s in acl["subjects"] if common_name in s["cert_common_names"]}
    ids = {rule for p in acl["policies"] if subjects & set(p["subjects"]) for rule in p["rules"]}
    return any(
        r["permission"] == "allow" and flow in r["flows"] and message in r["messages"]
        for r in acl["rules"]
        if r["id"] in ids and any(matches(e, key) for e in r["key_exprs"])
    )


FLEET = access_control(["r1", "r2"], ["pc"])
#: every identity of the fleet above: each service's of each robot, the learner host's
IDENTITIES = [*(service_common_name(s.name, r) for r in ("r1", "r2") for s in ROBOT_IDENTITIES), "pc"]


def hearers(key: str) -> set[str]:
    return {name for name in IDENTITIES if allows(FLEET, name, "egress", "put", key)}


def senders(key: str) -> set[str]:
    return {name for name in IDENTITIES if allows(FLEET, name, "ingress", "put", key)}


def test_the_acl_lets_each_identity_send_all_its_row_asks_but_a_tools_wildcard_sends() -> None:
    """Each service's identity, of each robot, gets its row's ``rights()`` (the console's Stop among
    them); the learner host gets the learner's and the tools', but the tools' sends to any key."""
    for robot in ("r1", "r2"):
        for spec in ROBOT_IDENTITIES:
            assert refused(FLEET, service_common_name(spec.name, robot), spec, robot) == set()
    gaps = set().union(*(refused(FLEET, "pc", spec) for spec in LEARNER_HOST_ROWS))
    assert gaps == {
        ("inject", "put", "**"),
        ("inject", "liveliness_token", "*/alive"),
        ("replay", "put", "**"),
        ("faults", "put", "**"),
        ("faults", "query", "**"),
        ("faults", "liveliness_token", "*/alive"),
    }


def test_each_service_may_put_only_what_its_row_publishes() -> None:
    for spec in ROBOT_IDENTITIES:
        (put,) = [r for r in FLEET["rules"] if r["id"].startswith(f"{spec.name}.r1-ingress") and "put" in r["messages"]]
        assert put["key_exprs"] == [keys.at("r1", f.key) for f in spec.publishes], spec.name
    assert senders(keys.action("r1")) == {"pc"}
    assert senders(keys.reading("r1", "talk")) == {"audio.r1"}
    assert senders(keys.web("r1", "frame")) == {"web.r1"}
    assert senders(keys.done("r2", "voice")) == {"voice.r2"}


def test_stop_pause_and_rest_go_from_the_console_and_the_learner_host_to_who_acts_on_them() -> None:
    """Over TLS, with a real router and sessions: tests/security/test_fleet.py, ``stop from ...``."""
    assert senders(keys.control("r1")) == {"web.r1", "pc"}
    assert hearers(keys.control("r1")) == {"motion.r1", "voice.r1", "web.r1", "pc"}


def test_camera_frames_reach_only_the_services_that_subscribe_to_them() -> None:
    """The table's: vision (the face's emotion) and range (its size) with the browser body; the web
    service is their source. Not the PC, whose tools subscribe to every key (``RAW_MEDIA``), nor the
    page's sound, which only audio hears."""
    assert hearers(keys.web("r1", "frame")) == {"vision.r1", "range.r1"}
    assert allows(FLEET, "pc", "ingress", "declare_subscriber", keys.everything("r1"))  # it may ask, gets no frame
    assert hearers(keys.web("r1", "audio")) == {"audio.r1"}  # the page's sound is raw media too
    assert not allows(FLEET, "voice.r1", "ingress", "declare_subscriber", keys.web("r1", "frame"))


def told_who_listens(rule: dict[str, Any]) -> bool:
    """A rule that lets the router tell a publisher that someone subscribes (no message's content)."""
    return rule["flows"] == ["egress"] and rule["messages"] == ["declare_subscriber"]


def test_no_robot_of_a_fleet_sends_or_hears_anothers_keys() -> None:
    """Every rule of r2's identities is under ``manami/r2/``, but that its publishers are told of a fleet
    learner host's subscriptions to every robot's keys (``manami/*/audio/talk``)."""
    r2 = tuple(f"{name}-" for name in IDENTITIES if name.endswith(".r2"))
    mine = [r for r in FLEET["rules"] if r["id"].startswith(r2)]
    assert {
        e for r in mine if not told_who_listens(r) for e in r["key_exprs"] if not e.startswith("manami/r2/")
    } == set()
    told = {e for r in mine if told_who_listens(r) for e in r["key_exprs"] if not e.startswith("manami/r2/")}
    assert told == {f"manami/*/{f.key}" for s in ROBOT_IDENTITIES for f in s.publishes}
    for key in (keys.step("r1"), keys.reading("r1", "talk"), keys.web("r1", "frame"), keys.control("r1")):
        assert not (hearers(key) | senders(key)) & set(r2), key


# --- the table is what the code does ------------------------------------------------------------------
def exercised(spec: ServiceSpec, part: str) -> set[str]:
    """The keys of ``part`` a session with the default back-ends and an avatar page on the web service's
    socket uses: not the browser back-ends' (the cues, the page's keys they hear)."""
    return {
        f.key for f in concrete(getattr(spec, part)) if not f.browser or (spec.name == "web" and part != "subscribes")
    }


@pytest.mark.process
@pytest.mark.slow
def test_a_real_session_uses_exactly_the_keys_of_the_table(robot: TestRobot) -> None:
    """Every service of ``manami up --body browser`` but with the default back-ends, an avatar page and a
    console on the web service's sockets: the keys put (heard on ``**``), the keys each service says it
    received (its status), the tokens held and the queryables answered are the table's."""
    from websockets.sync.client import connect

    running = [s for s in SERVICES if s.name != "router"]
    port = free_port()
    put: dict[str, bytes] = {}
    tokens: set[str] = set()
    lock = threading.Lock()
    prefix = keys.prefix(robot.id) + "/"

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            put.setdefault(str(sample.key_expr).removeprefix(prefix), sample.payload.to_bytes())

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with lock:
                tokens.add(str(sample.key_expr).removeprefix(prefix))

    with open_session(BusSettings(connect=(robot.endpoint,))) as session:
        session.declare_subscriber(keys.everything(robot.id), zenoh.handlers.Callback(on_sample, indirect=False))
        session.liveliness().declare_subscriber(
            keys.alive_any(robot.id), zenoh.handlers.Callback(on_token, indirect=False), history=True
        )
        started = [
            robot.start(
                s.name,
                wait=False,
                **(
                    {"web__listen": f"127.0.0.1:{port}", "web__token": "t0ken", "web__avatar_token": "av4tar"}
                    if s.name == "web"
                    else {}
                ),
            )
            for s in running
            if s.name != "learner"
        ]
        for process in started:
            robot.wait_up(process, timeout=60)
        with (
            connect(f"ws://127.0.0.1:{port}/ws/avatar?token=av4tar") as avatar,
            connect(f"ws://127.0.0.1:{port}/ws/console?token=t0ken") as console,
        ):
            robot.start("learner", learner__quiet=True, learner__step_interval=0.05)
            wait_until(lambda: len(robot.steps()) >= 2, 60, "two steps")
            avatar.send(struct.pack("<d", 1.7e12) + b"\xff\xd8\xff\xe0" + bytes(100))
            avatar.send(struct.pack("<d4sQ", 1.7e12, b"PCM1", 0) + bytes(3200))  # 0.1 s of the page's sound
            avatar.send('{"type": "done", "cue": 1, "part": "voice"}')
            console.send(json.dumps({"command": "marker", "note": "dataflow"}))
            marked = wait_until(lambda: [r for r in robot.steps() if r.markers], 30, "the console's marker in a step")
            last = robot.steps()[-1].step  # the participant tells the responses of recent steps again
            answers = {
                f.key: list(
                    session.get(
                        keys.at(robot.id, f.key) + (f"?step={last}" if f.key == services.RESPONSE else ""), timeout=5
                    )
                )
                for s in running
                for f in s.answers
            }
    with lock:
        heard_put, held = dict(put), set(tokens)

    expected_put = {key for s in running for key in exercised(s, "publishes")}
    assert set(heard_put) == expected_put
    for key, payload in heard_put.items():  # each carries the table's message type
        (kind,) = {f.message for s in running for f in s.publishes if f.key == key}
        assert kind is not None
        decode_checked(payload, kind)
    for spec in running:
        (status,) = [
            decode_checked(r.ok.payload.to_bytes(), ServiceStatus)
            for r in answers[services.status_key(spec.name)]
            if r.ok
        ]
        received = {key.removeprefix(prefix) for key in status.received if key.startswith(prefix)}
        assert received == exercised(spec, "subscribes"), spec.name
    assert held == {key for s in running for key in exercised(s, "tokens")}
    for spec in running:
        for flow in spec.answers:
            assert len(answers[flow.key]) == 1, (flow.key, answers[flow.key])
            (reply,) = answers[flow.key]
            assert reply.ok is not None, flow.key
            assert flow.message is not None
            decode_checked(reply.ok.payload.to_bytes(), flow.message)
    (marker,) = marked[0].markers  # the console's button, through the web service's control/command
    assert (marker.note, marker.source) == ("dataflow", "console")
