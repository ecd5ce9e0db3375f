"""``manami record FILE``: every message of a robot's session into an MCAP file.

MCAP is the robotics log format (it opens in Foxglove and Lichtblick). Each Zenoh key is a channel;
messages are stored as JSON (``message_encoding = "json"``) with the object schema of the channel's
own message type (``protocol.schemas``), the same schemas ``manami foxglove`` gives its live
channels, so a recording and a live session look the same in a viewer; the steps' Log lines
(forgetting, degraded steps, markers) go on ``manami/log`` as foxglove.Log in JSON, as the bridge
shows them live. Stops on Ctrl-C, after ``--duration`` or ``--count``. Raw media (camera frames: a
child's face) is left out unless ``--include-media`` is given; the file is 0600 in 0700 folders.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time

import msgspec

from protocol import keys
from protocol.codec import BadPayload, encode_json
from protocol.schemas import MESSAGE_ENCODING, SCHEMA_ENCODING, schema_bytes, schema_name
from services.common.private_files import open_private
from services.common.service import setup_logging, stop_on_signals
from services.foxglove.bridge import LOG_SCHEMA, LOG_TOPIC, log_json, step_log_lines
from services.tools.common import add_bus_arguments, add_media_argument, media_gate, decode_any, tool_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the MCAP file to write")
    add_bus_arguments(parser)
    parser.add_argument("--key", default="**", help="what to record, inside the robot (default: '**', everything)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    parser.add_argument("--count", type=int, default=0, help="stop after N messages")
    add_media_argument(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh
    from mcap.writer import Writer

    from protocol.bus import open_session

    setup_logging()
    media = media_gate(args)  # refused before it joins the bus
    config = tool_config(args)
    key = keys.everything(config.robot) if args.key == "**" else keys.absolute(config.robot, args.key)
    inbox: queue.SimpleQueue[tuple[str, int, msgspec.Struct, bytes]] = queue.SimpleQueue()
    bad = 0

    def callback(sample: zenoh.Sample) -> None:
        nonlocal bad
        received = time.time_ns()
        try:
            message = decode_any(sample.payload.to_bytes())
        except BadPayload:
            bad += 1
            return
        if not media.passes(message):
            return
        inbox.put((str(sample.key_expr), received, message, encode_json(message)))

    written = 0
    deadline = time.monotonic() + args.duration if args.duration else None
    with open_private(args.file, "wb") as handle:
        writer = Writer(handle)
        writer.start(profile="", library="manami")
        schemas: dict[type, int] = {}
        channels: dict[tuple[str, type], int] = {}
        log_channel: int | None = None
        with stop_on_signals() as stop, open_session(config.bus) as session:
            session.declare_subscriber(key, zenoh.handlers.Callback(callback, indirect=False))
            print(f"manami record: recording {key} to {args.file}", file=sys.stderr, flush=True)
            print(media.announcement("manami record"), file=sys.stderr, flush=True)
            while not stop.is_set() and (not args.count or written < args.count):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                try:
                    topic, stamp, message, data = inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                kind = type(message)
                channel = channels.get((topic, kind))
                if channel is None:
                    if kind not in schemas:
                        schemas[kind] = writer.register_schema(
                            name=schema_name(kind), encoding=SCHEMA_ENCODING, data=schema_bytes(kind)
                        )
                    channel = channels[(topic, kind)] = writer.register_channel(
                        topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schemas[kind]
                    )
                writer.add_message(channel, log_time=stamp, data=data, publish_time=stamp, sequence=written)
                written += 1
                for line in step_log_lines(topic, message):
                    if log_channel is None:
                        log_schema = writer.register_schema(
                            name="foxglove.Log", encoding=SCHEMA_ENCODING, data=msgspec.json.encode(LOG_SCHEMA)
                        )
                        log_channel = writer.register_channel(
                            topic=LOG_TOPIC, message_encoding=MESSAGE_ENCODING, schema_id=log_schema
                        )
                    writer.add_message(log_channel, log_time=stamp, data=log_json(line), publish_time=stamp)
                    print(f"manami record: {line.name} {line.message}", file=sys.stderr, flush=True)
        writer.finish()  # type: ignore[no-untyped-call]
    print(
        f"manami record: {written} messages on {len({t for t, _ in channels})} keys to {args.file}"
        + (f"; {bad} payloads were not manami messages" if bad else ""),
        file=sys.stderr,
    )
    left_out = media.summary("manami record")
    if left_out:
        print(left_out, file=sys.stderr)
    return 0
