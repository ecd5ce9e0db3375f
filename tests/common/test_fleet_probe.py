"""A fleet's simulated sensor (``run_sensor_service`` with ``robots``) answers the learner's presence
probe (step 0: is anyone there?) from its participant's stance, asked with a query each time: the
person there, their distance; the participant gone, no reading. A real Zenoh router on loopback, the
sensor on a thread."""

from __future__ import annotations

import threading

import zenoh

from protocol import keys
from protocol.bus import BusSettings, open_session
from protocol.codec import decode_checked, encode
from protocol.messages import PROBE_STEP, DistanceReading, Emotion, ParticipantResponse, SenseRequest
from services.config import load_config
from services.common.fleet_node import any_robot
from services.common.sensor_service import run_sensor_service
from services.range.backends import BACKENDS as RANGE
from services.range.core import RangeCore
from services.testing import loopback_router, wait_until

R = "r1"
STANCE = ParticipantResponse(
    robot=R, step=PROBE_STEP, action="", talk_seconds=0.0, distance_cm=120.0, emotion=Emotion.NEUTRAL, engagement=0.0
)


def test_a_fleet_sensor_answers_a_probe_from_the_participants_stance_and_none_once_it_is_gone() -> None:
    with loopback_router() as endpoint, open_session(BusSettings(mode="client", connect=(endpoint,))) as other:
        config = load_config(environ={}, overrides={"robots": [R], "bus.mode": "client", "bus.connect": [endpoint]})
        readings: list[DistanceReading] = []
        listener = other.declare_subscriber(
            any_robot(keys.reading("x", "distance")),
            zenoh.handlers.Callback(
                lambda s: readings.append(decode_checked(s.payload.to_bytes(), DistanceReading)), indirect=False
            ),
        )

        def stance(query: zenoh.Query) -> None:
            if query.parameters.get("step") == str(PROBE_STEP):
                query.reply(keys.response(R), encode(STANCE))

        participant = other.declare_queryable(keys.response(R), zenoh.handlers.Callback(stance, indirect=False))
        stop = threading.Event()
        sensor = threading.Thread(target=run_sensor_service, args=(config, stop, RangeCore, RANGE), daemon=True)
        sensor.start()
        try:

            def probe(timeout: float) -> None:
                other.put(
                    keys.sense(R, "distance"),
                    encode(SenseRequest(robot=R, step=PROBE_STEP, sensor="distance", timeout=timeout)),
                )

            def answered() -> DistanceReading | None:
                probe(1.0)  # again until the sensor's subscription has reached the router
                return next((r for r in readings if r.cm is not None), None)

            there = wait_until(answered, 10, "the probe's answer", interval=0.3)
            assert (there.robot, there.step, there.cm) == (R, PROBE_STEP, 120.0)
            participant.undeclare()  # the participant gone: its stance is not kept, nobody is there
            heard = len(readings)
            probe(0.3)
            # answered in order on the sensor's main thread: any late answer to the first probes comes first
            gone = wait_until(
                lambda: next((r for r in readings[heard:] if r.cm is None), None), 10, "a probe unanswered"
            )
            assert (gone.robot, gone.step) == (R, PROBE_STEP)
        finally:
            stop.set()
            sensor.join(10)
            listener.undeclare()
    assert not sensor.is_alive()
