"""Hostile and bad input, in process: the codec, the bus subscriber and the service cores.

Property-based (hypothesis): random bytes, any MessagePack, every message with one field replaced by
a hostile value; each is refused with ``BadPayload`` or, when accepted, is within every range the
contract gives. Then the fixes this fuzzing found, each with a test that fails without it.
"""

from __future__ import annotations

import logging
import math
import queue
import random
import threading
import time

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.bus import (
    MAX_MESSAGE,
    BusSettings,
    Counters,
    TypedPublisher,
    matched,
    open_session,
    subscribe,
    wait_matched,
)
from protocol.codec import MAX_PAYLOAD, BadPayload, decode_checked, encode
from protocol.catalogue import Motion, load_catalogue
from protocol.messages import (
    EMOTIONS,
    MAX_STEP,
    ActionCommand,
    ActuatorDone,
    BusMessage,
    DistanceReading,
    Emotion,
    EmotionReading,
    ParticipantResponse,
    SenseRequest,
    TalkReading,
)
from services.learner.settings import Deadlines
from services.faults.hostile import BAD_KINDS, LISTENED, _huge, bad_payloads, refused, template
from services.learner.algorithms import FracQLearning
from services.learner.cycle import EARLY_LIMIT, EARLY_STEPS, InteractionCycle
from services.learner.scoring import distance_score, emotion_score, reward_for, state_from_score, talk_score
from services.participant.__main__ import asked_step
from services.testing import loopback_router, wait_until
from services.up.processes import free_port

ROBOT = "r1"
KINDS = sorted({kind for kind, _ in LISTENED.values()}, key=lambda k: k.__name__)
EXAMPLES = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])

msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20,
)
hostile_values = (
    st.sampled_from(
        [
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
            86400.0001,
            10000.5,
            1.0001,
            "",
            "bored",
            "x" * 65,
            "../x",
            "r\x00",
            None,
            True,
            [],
            {},
            b"\x00",
        ]
    )
    | msgpack_values
)


def assert_within_the_contract(message: object) -> None:
    """What every accepted message must satisfy, checked by hand rather than by msgspec."""
    for name in message.__struct_fields__:
        value = getattr(message, name)
        if isinstance(value, float):
            assert math.isfinite(value), (name, value)
    assert 0 <= message.step <= MAX_STEP
    assert msgspec.msgpack.decode(encode(message), type=type(message)) == message
    if isinstance(message, TalkReading) and message.seconds is not None:
        assert 0 <= message.seconds <= 86400
    if isinstance(message, DistanceReading) and message.cm is not None:
        assert 0 <= message.cm <= 10000
    if isinstance(message, EmotionReading) and message.emotion is not None:
        assert message.emotion in EMOTIONS
    if isinstance(message, SenseRequest):
        assert message.sensor in ("talk", "distance", "emotion") and 0 <= message.timeout <= 86400
    if isinstance(message, ParticipantResponse):
        assert 0 <= message.engagement <= 1 and message.emotion in EMOTIONS
    if isinstance(message, ActionCommand):
        assert message.category >= 0


@pytest.mark.parametrize("kind", [*KINDS, BusMessage], ids=lambda k: getattr(k, "__name__", "BusMessage"))
@EXAMPLES
@given(data=st.binary(max_size=400))
def test_random_bytes_are_refused_or_valid(kind, data) -> None:
    try:
        message = decode_checked(data, kind)
    except BadPayload:
        return
    assert_within_the_contract(message)


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
@EXAMPLES
@given(value=msgpack_values)
def test_any_msgpack_of_the_wrong_shape_is_refused(kind, value) -> None:
    with pytest.raises(BadPayload):
        decode_checked(msgspec.msgpack.encode(value), kind)


@pytest.mark.parametrize("key", list(LISTENED))
@EXAMPLES
@given(data=st.data())
def test_a_message_with_one_hostile_field_is_refused_or_within_the_contract(key, data) -> None:
    message = template(key, ROBOT, data.draw(st.integers(min_value=0, max_value=MAX_STEP)))
    name = data.draw(st.sampled_from([k for k in message if k != "type"]))
    message[name] = data.draw(hostile_values)
    try:
        decoded = decode_checked(msgspec.msgpack.encode(message), LISTENED[key][0])
    except BadPayload as exc:
        assert str(exc)  # names the fault
        return
    assert_within_the_contract(decoded)


@pytest.mark.parametrize("key", list(LISTENED))
def test_the_fuzzers_payloads_of_every_kind_are_all_refused(key) -> None:
    rng = random.Random(key)
    payloads = bad_payloads(key, ROBOT, rng, 10 * len(BAD_KINDS))
    assert len(payloads) == 10 * len(BAD_KINDS)
    assert all(refused(p, LISTENED[key][0], ROBOT) for p in payloads)
    # and the template they are made from is valid: the refusals are the faults', not the template's
    assert not refused(msgspec.msgpack.encode(template(key, ROBOT, 5)), LISTENED[key][0], ROBOT)


# --- fixes -------------------------------------------------------------------------------------
def test_a_payload_over_the_size_limit_is_refused_before_it_is_decoded() -> None:
    # a valid done report but for its megabyte of error text: decoding it would allocate it all
    huge = encode(ActuatorDone(robot=ROBOT, step=1, service="motion", ok=False, error="x" * (1 << 20)))
    with pytest.raises(BadPayload, match=rf"payload of {len(huge)} bytes is over the {MAX_PAYLOAD}-byte limit"):
        decode_checked(huge, ActuatorDone)
    # the largest real messages are far below it
    action = decode_checked(msgspec.msgpack.encode(template("learner/action", ROBOT, 1)), ActionCommand).action
    assert len(encode(ActionCommand(robot="r" * 64, step=MAX_STEP, category=4, action=action))) < MAX_PAYLOAD // 16
    for key in LISTENED:
        assert refused(_huge(key, ROBOT, random.Random(key)), LISTENED[key][0], ROBOT)


def test_a_step_number_beyond_max_step_is_refused() -> None:
    for kind, fields in ((TalkReading, {"seconds": 1.0}), (ActuatorDone, {"service": "voice"})):
        decode_checked(encode(kind(robot=ROBOT, step=MAX_STEP, **fields)), kind)
        raw = msgspec.msgpack.encode({**msgspec.to_builtins(kind(robot=ROBOT, step=1, **fields)), "step": MAX_STEP + 1})
        with pytest.raises(BadPayload, match=r"Expected `int` <= 1000000000 - at `\$.step`"):
            decode_checked(raw, kind)


@pytest.mark.parametrize(
    ("text", "step"),
    [
        ("12", 12),
        ("0", 0),
        ("9999999999", 9999999999),
        (None, None),
        ("", None),
        ("-1", None),
        ("1e9", None),
        ("²", None),
        ("١٢", None),
        ("9" * 5000, None),
        ("1" * 11, None),
    ],
)
def test_a_recall_query_takes_only_a_plain_step_number(text, step) -> None:
    assert asked_step(text) == step


@pytest.fixture
def session():
    with open_session(BusSettings(mode="peer", listen=("tcp/127.0.0.1:0",))) as own:
        yield own


def test_a_full_inbox_drops_and_counts_instead_of_raising_into_zenoh(session, caplog) -> None:
    key = f"manami/{ROBOT}/audio/talk"
    counters = Counters()
    inbox: queue.Queue[TalkReading] = queue.Queue(maxsize=5)
    subscriber = subscribe(session, key, TalkReading, inbox.put_nowait, counters, ROBOT)
    with caplog.at_level(logging.WARNING, logger="protocol.bus"):
        for step in range(1, 21):
            session.put(key, encode(TalkReading(robot=ROBOT, step=step, seconds=3.0)))
        deadline = time.monotonic() + 5
        while sum(counters.snapshot()[1].values()) + sum(counters.snapshot()[0].values()) < 20:
            assert time.monotonic() < deadline, counters.snapshot()
            time.sleep(0.01)
    subscriber.undeclare()
    received, dropped, _ = counters.snapshot()
    assert received == {key: 5} and dropped == {key: 15}
    assert [inbox.get_nowait().step for _ in range(5)] == [1, 2, 3, 4, 5]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # no traceback per message
    assert len([r for r in caplog.records if "inbox is full" in r.getMessage()]) == 1  # rate-limited


def test_a_reply_cut_off_by_the_session_closing_is_no_error(caplog) -> None:
    """A service ending while Zenoh's thread still handles a request: the reply it can no longer send
    is dropped quietly (a traceback here once failed a signal test of manami up)."""
    key = f"manami/{ROBOT}/audio/talk"
    own = open_session(BusSettings(mode="peer", listen=("tcp/127.0.0.1:0",)))
    publisher = TypedPublisher(own, f"manami/{ROBOT}/audio/reading/talk")
    inside, go = threading.Event(), threading.Event()

    def reply(message: TalkReading) -> None:
        inside.set()
        go.wait(5)
        publisher.put(message)

    counters = Counters()
    subscribe(own, key, TalkReading, reply, counters, ROBOT)
    with caplog.at_level(logging.DEBUG, logger="protocol.bus"):
        threading.Thread(target=own.put, args=(key, encode(TalkReading(robot=ROBOT, step=1, seconds=3.0)))).start()
        assert inside.wait(5)
        closing = threading.Thread(target=own.close)
        closing.start()
        wait_until(own.is_closed, 5, "the session to close")
        go.set()
        wait_until(
            lambda: any("the session closed while it was handled" in r.getMessage() for r in caplog.records),
            5,
            "the reply to be dropped",
        )
        closing.join(5)
    assert not closing.is_alive()
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_publisher_is_matched_once_its_router_knows_a_subscriber_and_not_before() -> None:
    """Zenoh's ``matching_status`` object is always true: ``matched`` reads its field (inject, replay and
    the tests waited for nothing, and a client's first put could go no further than its router). The
    publisher is declared as inject and replay declare theirs; a ``TypedPublisher.matched`` is this."""
    key = f"manami/{ROBOT}/motion/action"
    with loopback_router() as endpoint, open_session(BusSettings(connect=(endpoint,))) as sender:
        publisher = sender.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        typed = TypedPublisher(sender, key)
        assert not matched(publisher) and not typed.matched
        started = time.monotonic()
        assert not wait_matched(publisher, 0.3)
        assert time.monotonic() - started >= 0.3
        with open_session(BusSettings(connect=(endpoint,))) as hearer:
            heard: queue.Queue[bytes] = queue.Queue()
            hearer.declare_subscriber(key, lambda sample: heard.put(sample.payload.to_bytes()))
            assert wait_matched(publisher, 10)
            wait_until(lambda: typed.matched, 10, "the typed publisher to be matched too")
            typed.put(TalkReading(robot=ROBOT, step=1, seconds=3.0))
            assert decode_checked(heard.get(timeout=5), TalkReading).seconds == 3.0
        wait_until(lambda: not matched(publisher), 10, "the match to end with the subscriber's session")


def test_a_huge_payload_on_the_bus_is_dropped_without_copying_it_out(session) -> None:
    key = f"manami/{ROBOT}/motion/done"
    counters = Counters()
    heard: list[ActuatorDone] = []
    subscriber = subscribe(session, key, ActuatorDone, heard.append, counters, ROBOT)
    session.put(key, encode(ActuatorDone(robot=ROBOT, step=1, service="motion", error="x" * (2 << 20))))
    session.put(key, encode(ActuatorDone(robot=ROBOT, step=2, service="motion")))
    deadline = time.monotonic() + 5
    while len(heard) < 1 or not counters.snapshot()[1]:
        assert time.monotonic() < deadline, counters.snapshot()
        time.sleep(0.01)
    subscriber.undeclare()
    assert [d.step for d in heard] == [2] and counters.snapshot()[1] == {key: 1}


def test_zenoh_drops_a_message_over_max_message_while_reassembling_it_and_the_link_stays_up() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    key = f"manami/{ROBOT}/motion/done"
    counters = Counters()
    heard: list[ActuatorDone] = []
    with (
        open_session(BusSettings(mode="peer", listen=(endpoint,), gossip=False)) as receiver,
        open_session(BusSettings(mode="peer", connect=(endpoint,), gossip=False)) as sender,
    ):
        subscribe(receiver, key, ActuatorDone, heard.append, counters, ROBOT)
        probe = encode(ActuatorDone(robot=ROBOT, step=1, service="motion"))
        deadline = time.monotonic() + 10
        while not heard:  # until the sender knows of the subscriber
            assert time.monotonic() < deadline, "the receiver heard nothing"
            sender.put(key, probe)
            time.sleep(0.05)
        block = zenoh.CongestionControl.BLOCK
        sender.put(key, b"\x00" * (8 * MAX_MESSAGE), congestion_control=block)  # never delivered
        sender.put(key, b"\x00" * (MAX_MESSAGE // 2), congestion_control=block)  # delivered, then refused
        sender.put(key, encode(ActuatorDone(robot=ROBOT, step=2, service="motion")), congestion_control=block)
        while not any(d.step == 2 for d in heard):
            assert time.monotonic() < deadline, counters.snapshot()
            time.sleep(0.01)
    assert counters.snapshot()[1] == {key: 1}  # only the half-megabyte one reached the service


# --- the interaction cycle under hostile but well-formed messages -------------------------------
DEADLINES = Deadlines(actuators=5.0, talk=60.0, distance=2.0, emotion=10.0, grace=0.5)
ALIVE = {"audio", "range", "vision", "motion", "voice"}


def real_readings(step: int) -> tuple[float, float, Emotion]:
    rng = random.Random(step)
    return float(rng.choice((0, 3, 6, 9, 12))), round(rng.uniform(5, 150), 1), rng.choice(EMOTIONS)


def noise_event(draw, learner_step: int):
    """A valid message the cycle must ignore: a step already passed or further ahead than it keeps."""
    past = st.integers(min_value=0, max_value=max(0, learner_step))
    ahead = st.integers(min_value=learner_step + EARLY_STEPS + 2, max_value=MAX_STEP)
    step = draw(past | ahead)
    kind = draw(st.sampled_from(["talk", "distance", "emotion", "motion", "voice"]))
    if kind == "talk":
        return TalkReading(robot=ROBOT, step=step, seconds=draw(st.none() | st.floats(0, 86400)))
    if kind == "distance":
        return DistanceReading(robot=ROBOT, step=step, cm=draw(st.none() | st.floats(0, 10000)))
    if kind == "emotion":
        return EmotionReading(robot=ROBOT, step=step, emotion=draw(st.none() | st.sampled_from(EMOTIONS)))
    return ActuatorDone(robot=ROBOT, step=step, service=kind, ok=draw(st.booleans()))


def run_steps(steps: int, noise=None) -> tuple[list, InteractionCycle]:
    cycle = InteractionCycle(FracQLearning(seed=11), ROBOT, DEADLINES, ALIVE, clock=lambda: 5.0)
    records, now = [], 0.0
    for _ in range(steps):
        out = cycle.begin(now)
        step = cycle.step
        talk, cm, emotion = real_readings(step)
        real = [
            ActuatorDone(robot=ROBOT, step=step, service="motion"),
            ActuatorDone(robot=ROBOT, step=step, service="voice"),
            TalkReading(robot=ROBOT, step=step, seconds=talk),
            DistanceReading(robot=ROBOT, step=step, cm=cm),
            EmotionReading(robot=ROBOT, step=step, emotion=emotion),
        ]
        for event in real:
            for extra in noise(cycle.learner.step) if noise else []:
                assert cycle.handle(extra, now) == []
            now += 0.01
            out = cycle.handle(event, now)
        (record,) = out
        records.append(record)
        assert len(cycle._early_readings) + len(cycle._early_done) <= 2 * EARLY_LIMIT
    return records, cycle


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_a_session_fed_noise_between_its_readings_learns_exactly_as_without_it(data) -> None:
    clean, _ = run_steps(12)
    noisy, cycle = run_steps(
        12,
        noise=lambda learner_step: [noise_event(data.draw, learner_step) for _ in range(data.draw(st.integers(0, 3)))],
    )
    assert noisy == clean
    for record in noisy:  # and each is what the scoring rules give for that step's real readings
        talk, cm, emotion = real_readings(record.step)
        score = talk_score(talk) + distance_score(cm) + emotion_score(emotion)
        assert (record.score, record.next_state, record.reward) == (
            score,
            state_from_score(score),
            reward_for(state_from_score(score)),
        )
        assert not record.degraded
    assert cycle.stale >= 0


def test_readings_for_absurd_steps_do_not_crowd_out_real_early_ones() -> None:
    cycle = InteractionCycle(FracQLearning(seed=11), ROBOT, DEADLINES, {"audio", "range", "vision"}, clock=lambda: 5.0)
    for i in range(EARLY_LIMIT + 10):  # far ahead, as a hostile flood sends them
        assert cycle.handle(TalkReading(robot=ROBOT, step=MAX_STEP - i, seconds=12.0), 0.0) == []
    assert cycle.stale == EARLY_LIMIT + 10 and not cycle._early_readings
    # the real early readings of step 1 (as inject sends them) are still kept, and used
    for reading in (
        TalkReading(robot=ROBOT, step=1, seconds=9.0),
        DistanceReading(robot=ROBOT, step=1, cm=35.0),
        EmotionReading(robot=ROBOT, step=1, emotion=Emotion.HAPPY),
    ):
        assert cycle.handle(reading, 0.0) == []
    command, record = cycle.begin(0.0)
    assert (record.talk_seconds, record.distance_cm, record.emotion, record.degraded) == (9.0, 35.0, "happy", False)
    assert record.score == 4.0 and record.reward == 10.0


class _Gives:
    """A sensor back-end that answers every request with one value."""

    def __init__(self, value: object) -> None:
        self.value = value

    def talk_seconds(self, step: int, timeout: float) -> object:
        return self.value

    distance_cm = emotion = talk_seconds


@pytest.mark.parametrize(("core", "value"), [("audio", 86400.5), ("audio", 1e300), ("range", 10000.1), ("range", 2e9)])
def test_a_back_end_value_beyond_the_contract_is_no_reading_not_one_the_learner_would_refuse(core, value) -> None:
    from services.audio.core import AudioCore
    from services.range.core import RangeCore

    core_class = {"audio": AudioCore, "range": RangeCore}[core]
    sensor_core = core_class(ROBOT, _Gives(value))
    reading = sensor_core.handle(SenseRequest(robot=ROBOT, step=3, sensor=core_class.sensor, timeout=1.0))
    assert reading == core_class(ROBOT, None).reading(3, None) and sensor_core.rejected == 1
    decode_checked(encode(reading), type(reading))  # what it publishes, the learner takes


def test_an_actuator_skips_commands_superseded_while_it_was_busy() -> None:
    from services.common.actuator_service import ActuatorCore

    core = ActuatorCore(ROBOT, backend=None)
    commands = [
        decode_checked(msgspec.msgpack.encode(template("learner/action", ROBOT, step)), ActionCommand)
        for step in (4, 5, 6)
    ]
    assert core.latest(commands).step == 6 and core.stale == 2


actions = st.builds(
    dict,
    # half of them the catalogue's ids (with any words and motion), half others
    id=st.from_regex(r"^[a-z0-9_]{1,64}$", fullmatch=True) | st.sampled_from(sorted(load_catalogue().index_of)),
    category=st.text(min_size=1, max_size=30),
    words=st.text(min_size=1, max_size=200),
    motion=st.sampled_from([m.value for m in Motion]),
)
commands = st.builds(
    dict,
    type=st.just("action"),
    robot=st.just(ROBOT),
    step=st.integers(0, MAX_STEP),
    category=st.integers(0, 2**63 - 1),
    action=actions,
)


@settings(max_examples=200, deadline=None)
@given(raw=st.lists(commands, max_size=20))
def test_the_participant_and_motion_cores_take_any_valid_command_without_raising(raw) -> None:
    from protocol.catalogue import load_catalogue
    from services.motion.backends.simulated import SimulatedArms, SimulatedArmsOptions
    from services.motion.core import MotionCore
    from services.participant.core import ParticipantCore
    from services.participant.person import PersonParams

    catalogue = load_catalogue()
    participant = ParticipantCore(ROBOT, catalogue, 1, PersonParams())
    arms = SimulatedArms(SimulatedArmsOptions())
    motion = MotionCore(ROBOT, arms, catalogue)
    answered: list[int] = []
    for item in raw:
        command = decode_checked(msgspec.msgpack.encode(item), ActionCommand)
        response = participant.respond(command)
        if response is not None:
            assert command.action.id in catalogue.index_of and (not answered or command.step > answered[-1])
            answered.append(command.step)
            assert_within_the_contract(decode_checked(encode(response), ParticipantResponse))
        performed = len(arms.performed)
        done = motion.handle(command)
        own = (
            catalogue.actions[catalogue.index_of[command.action.id]]
            if command.action.id in catalogue.index_of
            else None
        )
        # performed only when its id is the catalogue's, and then the catalogue's motion, whatever the command's
        assert done.ok is (own is not None) and done.step == command.step
        moved = own is not None and own.motion is not Motion.REST
        assert len(arms.performed) == performed + moved and (not moved or arms.performed[-1] is own.motion)
        assert motion.report("done").at_rest  # every motion ends with the arms down
