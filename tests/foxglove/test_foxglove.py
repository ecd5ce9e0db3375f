"""Foxglove, recorded and live: per-type schemas, the MCAP a real session records, the WebSocket bridge.

The live tests speak Foxglove's own WebSocket protocol (subprotocol ``foxglove.sdk.v1``) with the
``websockets`` library, as Foxglove and Lichtblick do: advertise, subscribe, binary message data,
service calls.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct

import jsonschema
import msgspec
import pytest

from protocol import keys
from protocol.codec import decode_json
from protocol.messages import ControlCommand, Marker, StepRecord
from protocol.schemas import key_types, schema_name
from services.experiments.study import add_participant
from services.foxglove.bridge import (
    ALL_ROBOTS,
    Level,
    Presence,
    BadServiceCall,
    control_of_call,
    step_log_lines,
)
from services.testing import TestRobot, paused_before, step_record, wait_until

SUBPROTOCOL = "foxglove.sdk.v1"


@pytest.mark.parametrize(
    ("record", "expected"),
    [
        (step_record(), []),
        (step_record(forgot=True), [(Level.INFO, "step 3: forgot, the frac Q-table was reset")]),
        (
            step_record(degraded=True, degraded_sensors=("talk", "emotion"), missing_actuators=("voice",)),
            [(Level.WARNING, "step 3: degraded (no reading from talk, emotion; not done: voice)")],
        ),
        (
            step_record(markers=(Marker(time=1700000000.5, note="she laughed", source="foxglove"),)),
            [(Level.INFO, "step 3: marker 'she laughed' from foxglove")],
        ),
    ],
)
def test_forgetting_and_degraded_steps_become_log_lines(record: StepRecord, expected) -> None:
    lines = step_log_lines(keys.step("r1"), record)
    assert [(line.level, line.message) for line in lines] == expected
    assert all(line.name == "r1/learner" and line.time == record.time for line in lines)


def test_a_service_that_leaves_and_returns_is_a_restart() -> None:
    presence = Presence()
    key = keys.alive("r1", "audio")
    messages = [presence.change(key, up, now=1.0).message for up in (True, False, True, False, True)]
    assert messages == [
        "audio is on the bus",
        "audio left the bus",
        "audio is back (restart 1)",
        "audio left the bus",
        "audio is back (restart 2)",
    ]
    assert presence.restarts == {"r1/audio": 2}


def test_a_service_call_becomes_the_consoles_control_message() -> None:
    key, command = control_of_call("marker", b'{"note": "participant laughed", "step": 12}', "r1", now=5.0)
    assert key == keys.control("r1")
    assert command == ControlCommand(
        robot="r1", command="marker", step=12, note="participant laughed", time=5.0, source="foxglove"
    )
    assert control_of_call("pause", b"", "r1", now=1.0)[1].command == "pause"
    assert control_of_call("stop", b'{"robot": "r2"}', ALL_ROBOTS, now=1.0)[0] == keys.control("r2")


@pytest.mark.parametrize(
    ("service", "payload", "bridged", "named"),
    [
        ("launch", b"{}", "r1", "no service 'launch'"),
        ("pause", b"{}", ALL_ROBOTS, "must name its robot"),
        ("pause", b'{"robot": "r2"}', "r1", "serves robot 'r1', not 'r2'"),
        ("pause", b'{"speed": 3}', "r1", "unknown field `speed`"),
        ("marker", b'{"note": "' + b"x" * 1001 + b'"}', "r1", "length <= 1000"),
        ("pause", b'{"robot": "bad robot"}', ALL_ROBOTS, "robot"),
    ],
)
def test_a_bad_service_call_is_refused_naming_the_fault(service, payload, bridged, named) -> None:
    with pytest.raises(BadServiceCall, match=re.escape(named)):
        control_of_call(service, payload, bridged, now=1.0)


@pytest.mark.process
def test_a_recorded_session_has_one_object_schema_per_channel_and_every_message_fits_it(
    robot: TestRobot, tmp_path
) -> None:
    from mcap.reader import make_reader

    recording = tmp_path / "session.mcap"
    recorder = robot.spawn("record", str(recording), name="record")
    wait_until(lambda: "recording" in recorder.log_text(), 20, "the recorder")
    robot.manami("up", "--config", str(robot.config), "--connect", robot.endpoint, "--steps", "5", timeout=90)
    wait_until(lambda: len(robot.steps()) == 5, 20, "the five steps in the log")
    # a step that forgot and was degraded, as a learner would publish it: its Log lines are recorded too
    robot.inject("""
        hold = 0.0
        [[message]]
        key = "learner/step"
        type = "step"
        algorithm = "frac"
        step = 6
        state = 0
        category = 1
        action = "joke_owl"
        talk_seconds = 0.0
        distance_cm = 150.0
        emotion = "sad"
        score = -3.0
        next_state = 0
        reward = -5.0
        forgot = true
        degraded = true
        degraded_sensors = ["distance", "emotion"]
        time = 1700000000.25
    """)
    wait_until(lambda: "step 6: degraded" in recorder.log_text(), 20, "the recorder to log the degraded step")
    assert recorder.stop() == 0
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    seen: dict[str, str] = {}
    logs: list[bytes] = []
    with open(recording, "rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            if schema.id not in validators:
                document = json.loads(schema.data)
                assert document["type"] == "object" and document["title"] == schema.name
                validators[schema.id] = jsonschema.Draft202012Validator(document)
            validators[schema.id].validate(json.loads(message.data))
            seen.setdefault(channel.topic, schema.name)
            if channel.topic == "manami/log":
                logs.append(message.data)
    assert seen[keys.step(robot.id)] == "manami.StepRecord"
    assert seen["manami/log"] == "foxglove.Log"
    assert [json.loads(m)["message"] for m in logs] == [
        "step 6: forgot, the frac Q-table was reset",
        "step 6: degraded (no reading from distance, emotion)",
    ]
    assert json.loads(logs[0])["timestamp"] == {"sec": 1700000000, "nsec": 250000000}
    assert seen[keys.action(robot.id)] == "manami.ActionCommand"
    assert seen[keys.reading(robot.id, "talk")] == "manami.TalkReading"
    table = key_types(robot.id)
    for topic, name in seen.items():
        if topic in table:
            assert name == schema_name(table[topic]), topic


# --- the live bridge, spoken to as Foxglove speaks ------------------------------------------------


class FoxgloveClient:
    """The client side of the foxglove.sdk.v1 protocol, just what the tests use."""

    def __init__(self, socket) -> None:
        self.socket = socket
        self.channels: dict[str, dict] = {}
        self.services: dict[str, dict] = {}
        self.subscriptions: dict[int, str] = {}

    async def next(self, timeout: float = 30.0):
        frame = await asyncio.wait_for(self.socket.recv(), timeout)
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in message["channels"]})
            elif message["op"] == "advertiseServices":
                self.services.update({s["name"]: s for s in message["services"]})
            return message
        return frame

    async def until(self, condition, what: str, timeout: float = 30.0):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while not condition():
            if loop.time() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            await self.next(deadline - loop.time())
        return condition()

    async def subscribe(self, topic: str, subscription: int) -> None:
        self.subscriptions[subscription] = topic
        channel = self.channels[topic]["id"]
        await self.socket.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel}]})
        )

    async def call(self, service: str, request: dict, call_id: int) -> bytes:
        encoding = b"json"
        payload = json.dumps(request).encode()
        frame = struct.pack("<BIII", 2, self.services[service]["id"], call_id, len(encoding)) + encoding + payload
        await self.socket.send(frame)
        while True:
            reply = await self.next()
            if isinstance(reply, dict) and reply.get("op") == "serviceCallFailure" and reply["callId"] == call_id:
                raise AssertionError(f"{service} failed: {reply['message']}")
            if isinstance(reply, bytes) and reply[0] == 3:
                _, _service, call, length = struct.unpack_from("<BIII", reply)
                if call == call_id:
                    return reply[13 + length :]


def message_data(frame: bytes) -> tuple[int, int, bytes] | None:
    """(subscription, log time ns, payload) of a binary MessageData frame, else None."""
    if not isinstance(frame, bytes) or frame[0] != 1:
        return None
    subscription, stamp = struct.unpack_from("<IQ", frame, 1)
    return subscription, stamp, frame[13:]


def start_bridge(robot: TestRobot):
    bridge = robot.spawn("foxglove", "--port", "0", name="foxglove")
    text = wait_until(lambda: re.search(r"on ws://127\.0\.0\.1:(\d+)", bridge.log_text()), 30, "the bridge to serve")
    return bridge, int(text.group(1))


@pytest.mark.process
def test_a_live_session_streams_its_steps_to_a_foxglove_client(robot: TestRobot) -> None:
    import websockets

    bridge, port = start_bridge(robot)
    topic = keys.step(robot.id)

    async def session() -> tuple[list[StepRecord], list[bytes]]:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as socket:
            assert socket.subprotocol == SUBPROTOCOL
            client = FoxgloveClient(socket)
            info = await client.next()
            assert info["op"] == "serverInfo" and "services" in info["capabilities"]
            await client.until(lambda: topic in client.channels and "pause" in client.services, "the step channel")
            channel = client.channels[topic]
            assert channel["encoding"] == "json" and channel["schemaName"] == "manami.StepRecord"
            assert json.loads(channel["schema"])["type"] == "object"
            await client.subscribe(topic, 7)
            await client.subscribe("manami/log", 8)
            runner = await asyncio.create_subprocess_exec(
                *robot.argv("up", "--config", str(robot.config), "--connect", robot.endpoint, "--steps", "4"),
                stdout=asyncio.subprocess.DEVNULL,
                stderr=asyncio.subprocess.DEVNULL,
                env=robot.env,
            )
            assert client.channels["manami/log"]["schemaName"] == "foxglove.Log"
            steps: list[StepRecord] = []
            logs: list[bytes] = []
            try:
                while len(steps) < 4 or not logs:
                    data = message_data(await client.next(60))
                    if data is not None and data[0] == 7:
                        steps.append(decode_json(data[2], StepRecord))
                    elif data is not None and data[0] == 8:
                        logs.append(data[2])
            finally:
                assert await asyncio.wait_for(runner.wait(), 90) == 0
            return steps, logs

    steps, logs = asyncio.run(session())
    assert [s.step for s in steps] == [1, 2, 3, 4]
    assert steps == robot.steps()[:4]
    # the services joining the bus are Log lines (protobuf foxglove.Log: the text is in the bytes)
    assert any(b"is on the bus" in line for line in logs)
    assert bridge.stop() == 0


@pytest.mark.slow
@pytest.mark.process
def test_the_pause_service_pauses_the_robot(robot: TestRobot) -> None:
    for name in ("participant", "audio", "range", "vision", "motion", "voice"):
        robot.start(name)
    learner = robot.start("learner", learner__step_interval=0.05)
    bridge, port = start_bridge(robot)
    wait_until(lambda: len(robot.steps()) >= 3, 30, "3 steps")

    async def call() -> bytes:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as socket:
            client = FoxgloveClient(socket)
            await client.until(lambda: "pause" in client.services, "the pause service")
            request = client.services["pause"]["request"]
            assert request["encoding"] == "json" and "robot" in json.loads(request["schema"])["properties"]
            return await client.call("pause", {"step": 2}, call_id=41)

    import websockets

    reply = msgspec.json.decode(asyncio.run(call()), type=ControlCommand)
    assert reply.command == "pause" and reply.robot == robot.id and reply.source == "foxglove" and reply.step == 2
    heard = wait_until(
        lambda: re.search(r"control: pause from foxglove (during|before) step \d+", learner.log_text()),
        10,
        "the learner to hear the pause",
    )
    paused = wait_until(lambda: re.search(r"paused before step (\d+)", learner.log_text()), 10, "the pause")
    assert int(paused.group(1)) == paused_before(heard[0])  # the step under way completed; none began after it
    during = int(paused.group(1)) - 1  # the last step logged
    assert [r.step for r in robot.steps()] == list(range(1, during + 1))
    assert learner.running() and bridge.stop() == 0


@pytest.mark.process
def test_a_port_in_use_is_refused_naming_the_flag(robot: TestRobot) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = robot.manami("foxglove", "--port", str(port), check=False, timeout=60)
    assert result.returncode == 2
    assert f"cannot serve WebSocket on 127.0.0.1:{port}" in result.stderr and "--port" in result.stderr


def frames_then_a_step(first_seq: int) -> str:
    """An inject script: two camera frames (a JPEG's first bytes), then a step record after them."""
    frames = "".join(
        f"""
        [[message]]
        at = {0.05 * index}
        key = "web/frame"
        type = "frame"
        jpeg = "/9j/4AAQSkZJRg=="
        seq = {first_seq + index}
        """
        for index in range(2)
    )
    return (
        "hold = 0.0\n"
        + frames
        + f"""
        [[message]]
        at = 0.3
        key = "learner/step"
        type = "step"
        algorithm = "frac"
        step = {first_seq}
        state = 1
        category = 1
        action = "joke_owl"
        talk_seconds = 0.0
        distance_cm = 50.0
        emotion = "happy"
        score = 2.0
        next_state = 2
        reward = 5.0
        forgot = false
        degraded = false
        time = 1700000000.25
        """
    )


@pytest.mark.process
def test_camera_frames_are_bridged_only_with_include_media(robot: TestRobot) -> None:
    import websockets

    kept_out, kept_out_port = start_bridge(robot)
    # --include-media for a participant whose consent gives the recording of media (participant.json)
    add_participant(robot.folder / "study", "S01", consent=("camera", "audio", "recording"))
    included = robot.spawn(
        "foxglove",
        "--port",
        "0",
        "--include-media",
        "--participant",
        "S01",
        "--study",
        str(robot.folder / "study"),
        name="foxglove-media",
    )
    served = wait_until(lambda: re.search(r"on ws://127\.0\.0\.1:(\d+)", included.log_text()), 30, "the bridge")
    steps, frames = keys.step(robot.id), keys.web(robot.id, "frame")

    async def session() -> tuple[list[dict], dict[str, dict]]:
        async with (
            websockets.connect(f"ws://127.0.0.1:{served.group(1)}", subprotocols=[SUBPROTOCOL]) as with_media,
            websockets.connect(f"ws://127.0.0.1:{kept_out_port}", subprotocols=[SUBPROTOCOL]) as without,
        ):
            shows, hides = FoxgloveClient(with_media), FoxgloveClient(without)
            for client in (shows, hides):
                await client.until(lambda c=client: steps in c.channels, "the step channel")
                await client.subscribe(steps, 1)
            step_seen: list[bytes] = []

            async def until_step(client: FoxgloveClient) -> None:
                step_seen.clear()
                while not step_seen:
                    data = message_data(await client.next())
                    if data is not None and data[0] == 1:
                        step_seen.append(data[2])

            await asyncio.to_thread(robot.inject, frames_then_a_step(1))
            await shows.until(lambda: frames in shows.channels, "the frame channel, with --include-media")
            await until_step(hides)  # the step came after the frames: they reached the bridge, and stayed there
            await shows.subscribe(frames, 2)
            await asyncio.to_thread(robot.inject, frames_then_a_step(3))
            received: list[dict] = []
            while not step_seen or len(received) < 2:
                data = message_data(await shows.next())
                if data is not None and data[0] == 2:
                    received.append(json.loads(data[2]))
                elif data is not None and data[0] == 1:
                    step_seen.append(data[2])
            await until_step(hides)
            return received, hides.channels

    received, channels_without_media = asyncio.run(session())
    assert [(f["seq"], f["jpeg"]) for f in received] == [(3, "/9j/4AAQSkZJRg=="), (4, "/9j/4AAQSkZJRg==")]
    assert frames not in channels_without_media
    assert kept_out.stop() == 0 and included.stop() == 0
    assert "left out 4 raw-media messages (CameraFrame, MicAudio)" in kept_out.log_text()
    assert "left out" not in included.log_text()
