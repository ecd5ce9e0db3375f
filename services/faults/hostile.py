"""Fault scenario "hostile": bad and malformed payloads on every key a service listens to, a running robot.

A robot (router, the six services and the simulated participant, real processes on loopback) runs a
session while a fuzzer on the bus sends, on every key some service subscribes to: random bytes,
valid MessagePack of the wrong shape, the key's message with one field of the wrong type, out of
range (negative, NaN, inf, huge numbers, unknown labels, step numbers beyond ``MAX_STEP``), missing
or of another robot, truncated, payloads of megabytes, and then a flood of them at thousands a
second; then valid readings the learner must ignore (steps already passed, steps far ahead), and
hostile queries on every queryable. Every payload sent is first checked here to be one the contract
refuses (``decode_checked`` plus the robot check), so each must show up as one drop in the status
counters of every service that listens to its key: bad inputs tried and rejected are compared
exactly. The session must go on as if nothing happened: steps keep completing, the log is whole,
and each step's readings are exactly the simulated participant's response for that step, scored by
the rules (the log replays onto the saved learner state).
"""

from __future__ import annotations

import math
import random
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from protocol import keys
from protocol.bus import MAX_MESSAGE, BusSettings, open_session
from protocol.catalogue import load_catalogue
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked
from protocol.messages import (
    MAX_STEP,
    ActuatorDone,
    DistanceReading,
    EmotionReading,
    ParticipantResponse,
    SenseRequest,
    ServiceStatus,
    TalkReading,
)
from protocol import services as services_table
from protocol.services import ROBOT_SERVICES, ServiceSpec
from services.faults.report import FaultReport
from services.learner.algorithms import make_learner
from services.learner.persistence import load_learner
from services.learner.replay import ReplayMismatch, replay
from services.learner.params import LearnerParams
from services.learner.scoring import distance_score, emotion_score, reward_for, state_from_score, talk_score
from services.testing import TestRobot, wait_until

NAME = "hostile"
SERVICES = ROBOT_SERVICES
#: the keys some service of the scenario subscribes to that it does not fuzz, and why
NOT_FUZZED: dict[str, str] = {
    services_table.CONTROL: "the operator's controls are not among the step's inputs this scenario fuzzes (it never did)",
}


def listened(table: tuple[ServiceSpec, ...] = services_table.SERVICES) -> dict[str, tuple[type, tuple[str, ...]]]:
    """Every key a service of the scenario (the learner and ``SERVICES``, default back-ends) subscribes
    to, after ``manami/<robot>/``: its message type and its listeners, from the service table."""
    running = [services_table.service(name, table) for name in ("learner", *SERVICES)]
    out: dict[str, tuple[type, tuple[str, ...]]] = {}
    for spec in running:
        for flow in spec.subscribes:
            if flow.browser or flow.key in NOT_FUZZED or flow.key in out or flow.message is None:
                continue
            out[flow.key] = (flow.message, tuple(s.name for s in services_table.listeners(flow.key, running)))
    return out


#: every key a service subscribes to (after ``manami/<robot>/``): its message type and its listeners
LISTENED: dict[str, tuple[type, tuple[str, ...]]] = listened()


def answered(table: tuple[ServiceSpec, ...] = services_table.SERVICES) -> tuple[str, ...]:
    """Every key a service of the scenario answers gets on (its status, the pose, a past response, the
    learner's tables), after ``manami/<robot>/``, from the service table."""
    running = [services_table.service(name, table) for name in ("learner", *SERVICES)]
    return tuple(dict.fromkeys(flow.key for spec in running for flow in spec.answers if not flow.browser))


#: the keys whose valid messages only the learner hears, and it must ignore for a past or far step
LEARNER_KEYS = tuple(key for key, (_, listeners) in LISTENED.items() if listeners == ("learner",))


# --- payloads ---------------------------------------------------------------------------------
def template(key: str, robot: str, step: int) -> dict[str, Any]:
    """A valid message for ``key`` as a plain dict, the base the bad ones are made from."""
    kind = LISTENED[key][0]
    if kind is TalkReading:
        return {"type": "talk", "robot": robot, "step": step, "seconds": 6.0}
    if kind is DistanceReading:
        return {"type": "distance", "robot": robot, "step": step, "cm": 35.0}
    if kind is EmotionReading:
        return {"type": "emotion", "robot": robot, "step": step, "emotion": "happy"}
    if kind is ActuatorDone:
        return {"type": "done", "robot": robot, "step": step, "service": key.split("/")[0], "ok": True, "error": ""}
    if kind is SenseRequest:
        return {"type": "sense", "robot": robot, "step": step, "sensor": key.rsplit("/", 1)[1], "timeout": 1.0}
    if kind is ParticipantResponse:
        return {
            "type": "response",
            "robot": robot,
            "step": step,
            "action": "joke_owl",
            "talk_seconds": 3.0,
            "distance_cm": 50.0,
            "emotion": "neutral",
            "engagement": 0.5,
        }
    action = load_catalogue().actions[0]
    return {"type": "action", "robot": robot, "step": step, "category": 0, "action": msgspec.to_builtins(action)}


_HOSTILE_NUMBERS: tuple[Any, ...] = (
    -1,
    -1.0,
    -1e300,
    math.nan,
    math.inf,
    -math.inf,
    2**63 - 1,
    -(2**63),
    2**64 - 1,
    MAX_STEP + 1,
    10**18,
    86401.0,
    1e308,
)
_HOSTILE_STRINGS: tuple[str, ...] = (
    "",
    "bored",
    "HAPPY",
    "x" * 65,
    "../../etc/passwd",
    "robot\x00id",
    "ロボット",
    "another_robot",
    "r" * 40_000,
)
_WRONG_TYPES: tuple[Any, ...] = (None, True, "7", b"\x00\x01", [], [1, 2], {}, {"a": 1}, 3.5, -4)


def _random_object(rng: random.Random, depth: int = 0) -> Any:
    choice = rng.randrange(9 if depth < 3 else 6)
    if choice == 0:
        return None
    if choice == 1:
        return rng.random() < 0.5
    if choice == 2:
        return rng.randint(-(2**63), 2**64 - 1)
    if choice == 3:
        return rng.choice((rng.uniform(-1e9, 1e9), math.nan, math.inf, -0.0))
    if choice == 4:
        return "".join(chr(rng.randrange(32, 0x3000)) for _ in range(rng.randrange(12)))
    if choice == 5:
        return rng.randbytes(rng.randrange(16))
    if choice in (6, 7):
        return [_random_object(rng, depth + 1) for _ in range(rng.randrange(5))]
    return {
        rng.choice(("type", "robot", "step", "seconds", "x", "")): _random_object(rng, depth + 1)
        for _ in range(rng.randrange(5))
    }


def _mutated(base: dict[str, Any], rng: random.Random, values: tuple[Any, ...]) -> dict[str, Any]:
    message = dict(base)
    name = rng.choice([k for k in message if k != "type"])
    message[name] = rng.choice(values)
    return message


#: name -> how to make one bad payload of that kind for a key: (key, robot, rng) -> bytes
def _random_bytes(key: str, robot: str, rng: random.Random) -> bytes:
    return rng.randbytes(rng.randrange(1, 300))


def _wrong_shape(key: str, robot: str, rng: random.Random) -> bytes:
    return msgspec.msgpack.encode(_random_object(rng))


def _wrong_type(key: str, robot: str, rng: random.Random) -> bytes:
    return msgspec.msgpack.encode(_mutated(template(key, robot, 0), rng, _WRONG_TYPES))


def _out_of_range(key: str, robot: str, rng: random.Random) -> bytes:
    values = _HOSTILE_NUMBERS + _HOSTILE_STRINGS
    return msgspec.msgpack.encode(_mutated(template(key, robot, 0), rng, values))


def _wrong_robot(key: str, robot: str, rng: random.Random) -> bytes:
    message = template(key, robot, 0)
    message["robot"] = rng.choice(("another_robot", robot + "x", robot.upper(), "", "a" * 65, "r/../x"))
    return msgspec.msgpack.encode(message)


def _another_message(key: str, robot: str, rng: random.Random) -> bytes:
    others = [k for k in LISTENED if LISTENED[k][0] is not LISTENED[key][0]]
    return msgspec.msgpack.encode(template(rng.choice(others), robot, 0))


def _missing_field(key: str, robot: str, rng: random.Random) -> bytes:
    message = template(key, robot, 0)
    required = [k for k in message if k not in ("type", "ok", "error", "seconds", "cm", "emotion")]
    del message[rng.choice(required)]
    return msgspec.msgpack.encode(message)


def _truncated(key: str, robot: str, rng: random.Random) -> bytes:
    whole = msgspec.msgpack.encode(template(key, robot, 0))
    return whole[: rng.randrange(1, len(whole))]


def _unknown_tag(key: str, robot: str, rng: random.Random) -> bytes:
    message = template(key, robot, 0)
    message["type"] = rng.choice(("", "Talk", "step", "status", "pose", "x" * 1000, 7, None))
    return msgspec.msgpack.encode(message)


def _huge(key: str, robot: str, rng: random.Random) -> bytes:
    """Up to a megabyte (what Zenoh lets through): random, or the key's own message carrying a huge string."""
    size = rng.choice((MAX_PAYLOAD + 1, MAX_MESSAGE // 2, MAX_MESSAGE - (64 << 10)))
    if rng.random() < 0.5:
        return rng.randbytes(size)
    message = template(key, robot, 0)
    name = "error" if "error" in message else rng.choice([k for k in message if k != "type"])
    message[name] = "x" * size
    return msgspec.msgpack.encode(message)


BAD_KINDS: dict[str, Callable[[str, str, random.Random], bytes]] = {
    "random bytes": _random_bytes,
    "wrong shape": _wrong_shape,
    "wrong type": _wrong_type,
    "out of range": _out_of_range,
    "wrong robot": _wrong_robot,
    "another message": _another_message,
    "missing field": _missing_field,
    "truncated": _truncated,
    "unknown tag": _unknown_tag,
}


def refused(payload: bytes, kind: type, robot: str) -> bool:
    """Whether a receiver of ``kind`` for ``robot`` refuses ``payload`` (as ``protocol.bus.subscribe`` does)."""
    try:
        message = decode_checked(payload, kind)
    except BadPayload:
        return True
    return getattr(message, "robot", robot) != robot


def bad_payloads(key: str, robot: str, rng: random.Random, count: int) -> list[bytes]:
    """``count`` payloads for ``key`` that its receivers must refuse, the kinds taken in turn."""
    kind = LISTENED[key][0]
    makers = list(BAD_KINDS.values())
    out: list[bytes] = []
    attempt = 0
    while len(out) < count:
        payload = makers[attempt % len(makers)](key, robot, rng)
        attempt += 1
        if refused(payload, kind, robot):  # the rare one that happens to be valid is not sent
            out.append(payload)
    return out


def hostile_selectors(robot: str, rng: random.Random, count: int) -> list[str]:
    """Gets on every queryable with parameters that are not what it expects."""
    queryables = [f"{keys.prefix(robot)}/{key}" for key in answered()]
    junk = [
        "step=" + "9" * 5000,
        "step=-1",
        "step=²",
        "step=1e9",
        "step=",
        "step",
        "a=b;step=0x10",
        "step=%00",
        "step=" + "1" * 11,
        "=" * 100,
    ]
    out = []
    for i in range(count):
        parameters = (
            junk[i % len(junk)]
            if i < len(junk) * 2
            else "".join(rng.choice("abcdefghijstep=0123456789;&") for _ in range(rng.randrange(1, 60)))
        )
        out.append(f"{rng.choice(queryables)}?{parameters}")
    return out


# --- the run ----------------------------------------------------------------------------------
@dataclass
class Plan:
    per_key: int  # bad payloads per key, of the kinds in turn
    huge_per_key: int
    oversized: tuple[int, ...]  # sizes of messages beyond MAX_MESSAGE, each sent on every key
    flood_seconds: float
    flood_rate: float  # payloads a second, over all keys
    stale_per_key: int  # valid readings the learner must ignore, per learner key
    queries: int


QUICK = Plan(
    per_key=120, huge_per_key=2, oversized=(32 << 20,), flood_seconds=2.0, flood_rate=2000, stale_per_key=10, queries=40
)
FULL = Plan(
    per_key=1000,
    huge_per_key=6,
    oversized=(64 << 20, 64 << 20),
    flood_seconds=10.0,
    flood_rate=4000,
    stale_per_key=50,
    queries=300,
)


@dataclass
class Tally:
    sent: dict[str, int] = field(default_factory=dict)  # relative key -> bad payloads sent
    stale_sent: int = 0
    oversized_sent: int = 0
    tokens: int = 0
    queries: int = 0
    query_errors: int = 0
    flood_sent: int = 0
    flood_seconds: float = 0.0

    def add(self, key: str, n: int = 1) -> None:
        self.sent[key] = self.sent.get(key, 0) + n


def statuses(session: zenoh.Session, robot: str, timeout: float = 3.0) -> dict[str, ServiceStatus]:
    out: dict[str, ServiceStatus] = {}
    for service in ("learner", *SERVICES):
        for reply in session.get(keys.status(robot, service), timeout=timeout):
            if reply.ok is not None:
                status = decode_checked(reply.ok.payload.to_bytes(), ServiceStatus)
                out[status.service] = status
    return out


def participant_heard(session: zenoh.Session, robot: str) -> bool:
    """Whether this session's subscriber is known to the participant (its publisher then matches it)."""
    status = statuses(session, robot, timeout=1.0).get("participant")
    return status is not None


def _put(session: zenoh.Session, key: str, payload: bytes) -> None:
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def _fuzz(session: zenoh.Session, robot: str, plan: Plan, rng: random.Random, tally: Tally) -> None:
    for key in LISTENED:
        absolute = f"{keys.prefix(robot)}/{key}"
        for payload in bad_payloads(key, robot, rng, plan.per_key):
            _put(session, absolute, payload)
            tally.add(key)
        for _ in range(plan.huge_per_key):
            _put(session, absolute, _huge(key, robot, rng))
            tally.add(key)


def _oversized(session: zenoh.Session, robot: str, plan: Plan, tally: Tally) -> None:
    """Messages Zenoh refuses to reassemble (over ``MAX_MESSAGE``): no service ever sees them."""
    for size in plan.oversized:
        payload = b"\xc1" * size
        for key in LISTENED:
            _put(session, f"{keys.prefix(robot)}/{key}", payload)
            tally.oversized_sent += 1


def peak_rss_mib(pid: int) -> float:
    """The most resident memory the process ever had (VmHWM)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _flood(session: zenoh.Session, robot: str, plan: Plan, rng: random.Random, tally: Tally) -> None:
    """Bad payloads round-robin over every key at ``flood_rate`` a second for ``flood_seconds``."""
    pool = [(key, payload) for key in LISTENED for payload in bad_payloads(key, robot, rng, 20)]
    rng.shuffle(pool)
    started = time.monotonic()
    interval = 1.0 / plan.flood_rate
    i = 0
    while (now := time.monotonic()) - started < plan.flood_seconds:
        due = int((now - started) / interval) + 1
        while i < due:
            key, payload = pool[i % len(pool)]
            _put(session, f"{keys.prefix(robot)}/{key}", payload)
            tally.add(key)
            i += 1
        time.sleep(interval)
    tally.flood_sent, tally.flood_seconds = i, time.monotonic() - started


def _stale(session: zenoh.Session, robot: str, plan: Plan, tally: Tally) -> None:
    """Valid readings and done reports the learner must not use: step 0 (passed) and ``MAX_STEP`` (far ahead)."""
    for key in LEARNER_KEYS:
        for i in range(plan.stale_per_key):
            message = template(key, robot, 0 if i % 2 == 0 else MAX_STEP)
            _put(session, f"{keys.prefix(robot)}/{key}", msgspec.msgpack.encode(message))
            tally.stale_sent += 1


def _queries(session: zenoh.Session, robot: str, plan: Plan, rng: random.Random, tally: Tally) -> None:
    for selector in hostile_selectors(robot, rng, plan.queries):
        try:
            payload = rng.randbytes(rng.randrange(0, 64)) if rng.random() < 0.5 else None
            for _reply in session.get(selector, timeout=0.5, payload=payload):
                pass
        except zenoh.ZError:
            tally.query_errors += 1  # a selector Zenoh itself refuses never reaches a service
        tally.queries += 1


def _tokens(session: zenoh.Session, robot: str, rng: random.Random, tally: Tally, count: int = 20) -> None:
    """Liveliness tokens of services that do not exist, coming and going (the learner and motion watch them)."""
    names = [f"bogus{i}" for i in range(count // 2)] + [
        "".join(rng.choice("abcdefghijklmnopqrstuvwxyz0123456789_-") for _ in range(rng.randrange(1, 60)))
        for _ in range(count - count // 2)
    ]
    held = [session.liveliness().declare_token(f"{keys.prefix(robot)}/{name}/alive") for name in names]
    time.sleep(0.2)
    for token in held:
        token.undeclare()
    tally.tokens += len(held)


def _check_log(
    records: list[Any], responses: dict[int, ParticipantResponse], problems: list[str], params: LearnerParams
) -> None:
    """The log's own rules; the rewards are the learner's as configured (``params``), not the defaults."""
    for before, after in zip(records, records[1:]):
        if after.state != before.next_state:
            problems.append(f"step {after.step}: state {after.state} is not the previous S' {before.next_state}")
    first_heard = min(responses, default=0)
    for record in records:
        response = responses.get(record.step)
        if record.degraded:
            problems.append(f"step {record.step} is degraded: {record.degraded_sensors} {record.missing_actuators}")
        if response is None:
            if record.step > first_heard:  # (a step before this session's subscriber was matched is not checked)
                problems.append(f"step {record.step}: no participant response was heard")
        elif (record.talk_seconds, record.distance_cm, record.emotion) != (
            response.talk_seconds,
            response.distance_cm,
            response.emotion,
        ):
            problems.append(
                f"step {record.step}: readings {(record.talk_seconds, record.distance_cm, record.emotion)}"
                f" are not the participant's {(response.talk_seconds, response.distance_cm, response.emotion)}"
            )
        score = talk_score(record.talk_seconds) + distance_score(record.distance_cm) + emotion_score(record.emotion)
        next_state = state_from_score(score)
        if (record.score, record.next_state, record.reward) != (
            score,
            next_state,
            reward_for(next_state, params.rewards),
        ):
            problems.append(
                f"step {record.step}: score/state/reward {record.score}/{record.next_state}/{record.reward}"
                f" do not follow from its readings"
            )


_WARNING = re.compile(r"dropped a bad payload on (\S+):")


def run(work_dir: Path, quick: bool) -> FaultReport:
    """Fuzz a running robot's every key (and queryable) while a session runs; the figures and any problems."""
    plan = QUICK if quick else FULL
    rng = random.Random(20261212)
    robot = TestRobot(work_dir)
    tally = Tally()
    problems: list[str] = []
    responses: dict[int, ParticipantResponse] = {}
    lock = threading.Lock()
    try:
        robot.start("router")
        processes = {name: robot.start(name) for name in SERVICES}
        with open_session(BusSettings(connect=(robot.endpoint,))) as session:

            def heard(sample: zenoh.Sample) -> None:
                payload = sample.payload.to_bytes()
                if refused(payload, ParticipantResponse, robot.id):
                    return  # the fuzz's own, heard here too
                response = decode_checked(payload, ParticipantResponse)
                with lock:
                    responses[response.step] = response

            # the participant's every response is heard here, so each step's readings can be checked
            listener = session.declare_subscriber(keys.response(robot.id), heard)
            wait_until(lambda: participant_heard(session, robot.id), 10, "the participant to hear this session")
            processes["learner"] = robot.start("learner", learner__step_interval=0.02, learner__quiet=True)
            wait_until(lambda: len(robot.steps()) >= 3, 30, "3 steps before the fuzz")
            before = statuses(session, robot.id)
            rss_before = {name: (p.rss_kib() or 0) / 1024 for name, p in processes.items()}
            steps_before = len(robot.steps())
            fuzz_started = time.monotonic()
            peak_before = {name: peak_rss_mib(p.pid) for name, p in processes.items()}
            _oversized(session, robot.id, plan, tally)
            statuses(session, robot.id)  # each service has answered since: what was sent before is handled
            peak_growth = {name: peak_rss_mib(p.pid) - peak_before[name] for name, p in processes.items()}
            _fuzz(session, robot.id, plan, rng, tally)
            _flood(session, robot.id, plan, rng, tally)
            _stale(session, robot.id, plan, tally)
            _queries(session, robot.id, plan, rng, tally)
            _tokens(session, robot.id, rng, tally)
            fuzz_seconds = time.monotonic() - fuzz_started
            steps_during = len(robot.steps()) - steps_before

            def counted() -> dict[str, ServiceStatus] | None:
                now = statuses(session, robot.id)
                for key, (_, listeners) in LISTENED.items():
                    absolute = f"{keys.prefix(robot.id)}/{key}"
                    for service in listeners:
                        if service not in now:
                            return None
                        delta = now[service].dropped.get(absolute, 0) - before[service].dropped.get(absolute, 0)
                        if delta < tally.sent.get(key, 0):
                            return None
                if now["learner"].stale - before["learner"].stale < tally.stale_sent:
                    return None
                return now

            try:
                after = wait_until(counted, 30, "every bad payload to be counted", interval=0.5)
            except AssertionError as exc:
                problems.append(str(exc))
                after = statuses(session, robot.id)
            at = len(robot.steps())
            wait_until(lambda: len(robot.steps()) >= at + 3, 30, "3 steps after the fuzz")
            rss_after = {name: (p.rss_kib() or 0) / 1024 for name, p in processes.items()}
            processes["learner"].stop(timeout=10)
            listener.undeclare()
        for name, process in processes.items():
            if name != "learner" and not process.running():
                problems.append(f"{name} exited with {process.popen.returncode}")
        if processes["learner"].popen.returncode != 0:
            problems.append(f"the learner exited with {processes['learner'].popen.returncode}")

        # an oversized message (0xc1 bytes: never valid) is dropped by Zenoh, or, now and then, delivered
        # whole and then refused by the service: it adds 0 or 1 to the count
        rejected, extra = 0, len(plan.oversized)
        for key, (_, listeners) in LISTENED.items():
            absolute = f"{keys.prefix(robot.id)}/{key}"
            sent = tally.sent.get(key, 0)
            deltas = [
                after.get(s, before[s]).dropped.get(absolute, 0) - before[s].dropped.get(absolute, 0) for s in listeners
            ]
            if not all(sent <= delta <= sent + extra for delta in deltas):
                problems.append(f"{key}: {deltas} drops counted for {sent} bad payloads and {extra} oversized sent")
                rejected += min(min(deltas), sent)
            else:
                rejected += sent + extra
        stale = after["learner"].stale - before["learner"].stale if "learner" in after else 0
        if stale != tally.stale_sent:
            problems.append(f"the learner counted {stale} stale messages for {tally.stale_sent} sent")

        records = robot.steps()
        numbers = [r.step for r in records]
        lost = (max(numbers) - len(set(numbers))) if numbers else 0
        duplicated = len(numbers) - len(set(numbers))
        state = load_learner(robot.data / "learner-frac.json")
        with lock:
            _check_log(records, dict(responses), problems, state.params)
        try:
            fresh = make_learner(state.algorithm, catalogue=state.catalogue, params=state.params, seed=state.seed)
            if replay(records, fresh).to_state() != state.to_state():
                problems.append("the log replayed through a fresh learner does not give the saved state")
        except ReplayMismatch as exc:
            problems.append(f"the log does not replay: {exc}")

        warnings: dict[tuple[str, str], int] = {}
        for name in ("learner", *SERVICES):
            text = (robot.logs / f"{name}.log").read_text(errors="replace")
            if "Traceback" in text:
                problems.append(f"{name} logged a traceback")
            for key in _WARNING.findall(text):
                warnings[(name, key)] = warnings.get((name, key), 0) + 1
        # rate-limited: one warning per key, then at most one every WARN_INTERVAL (10 s) s
        allowed = 2 + int(fuzz_seconds / 10)
        flooded = {k: n for k, n in warnings.items() if n > allowed}
        if flooded:
            problems.append(f"warnings not rate-limited: {flooded}")
        growth = {name: round(rss_after[name] - rss_before[name], 1) for name in processes}
        biggest = max(growth, key=lambda name: growth[name])
        peak = max(peak_growth, key=lambda name: peak_growth[name])
        if plan.oversized and peak_growth[peak] * (1 << 20) >= min(plan.oversized) / 2:
            problems.append(f"{peak}'s peak memory grew {peak_growth[peak]:.1f} MiB with the oversized messages")
        tried = sum(tally.sent.values()) + tally.oversized_sent
        notes = (
            f"{tried} bad payloads on {len(LISTENED)} keys ({len(BAD_KINDS)} kinds, {plan.huge_per_key} of up to 1 MiB"
            f" per key), of them a flood of {tally.flood_sent} in {tally.flood_seconds:.1f} s"
            f" ({tally.flood_sent / max(tally.flood_seconds, 1e-9):.0f}/s); {tally.oversized_sent} oversized messages"
            f" ({', '.join(f'{n >> 20} MiB' for n in plan.oversized)}) refused by Zenoh or the service, peak RSS growth max"
            f" {peak_growth[peak]:+.1f} MiB ({peak}); {tally.stale_sent} valid but stale readings"
            f" (learner counted {stale}); {tally.queries} hostile queries ({tally.query_errors} refused by Zenoh);"
            f" {tally.tokens} liveliness tokens of services that do not exist;"
            f" {steps_during} steps completed during the {fuzz_seconds:.1f} s of fuzzing; RSS growth max"
            f" {growth[biggest]:+.1f} MiB ({biggest}); problems: {'; '.join(problems[:10]) or 'none'}"
        )
        return FaultReport(
            name=NAME,
            faults_injected=tried + tally.stale_sent + tally.queries + tally.tokens,
            steps_completed=len(set(numbers)),
            steps_lost=lost,
            steps_duplicated=duplicated,
            bad_inputs_tried=tried,
            bad_inputs_rejected=rejected,
            recovery_seconds=[],
            notes=notes,
        )
    finally:
        robot.stop_all()
