"""``manami record FILE``: every message of a robot's session into an MCAP file.

MCAP is the robotics log format (it opens in Foxglove). Each Zenoh key is a channel; messages are
stored as JSON (``message_encoding = "json"``) with one JSON Schema of every manami message, so a
viewer can show the fields. Stops on Ctrl-C, after ``--duration`` or ``--count``.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time

import msgspec

from protocol import keys
from protocol.codec import BadPayload, encode_json
from protocol.messages import BusMessage
from services.common.service import setup_logging, stop_on_signals
from services.tools.common import add_bus_arguments, decode_any, tool_config

SCHEMA_NAME = "manami.BusMessage"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the MCAP file to write")
    add_bus_arguments(parser)
    parser.add_argument("--key", default="**", help="what to record, inside the robot (default: '**', everything)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    parser.add_argument("--count", type=int, default=0, help="stop after N messages")


def run(args: argparse.Namespace) -> int:
    import zenoh
    from mcap.writer import Writer

    from protocol.bus import open_session

    setup_logging()
    config = tool_config(args)
    key = keys.everything(config.robot) if args.key == "**" else keys.absolute(config.robot, args.key)
    inbox: queue.SimpleQueue[tuple[str, int, bytes]] = queue.SimpleQueue()
    bad = 0

    def callback(sample: zenoh.Sample) -> None:
        nonlocal bad
        received = time.time_ns()
        try:
            message = decode_any(sample.payload.to_bytes())
        except BadPayload:
            bad += 1
            return
        inbox.put((str(sample.key_expr), received, encode_json(message)))

    written = 0
    deadline = time.monotonic() + args.duration if args.duration else None
    with open(args.file, "wb") as handle:
        writer = Writer(handle)
        writer.start(profile="", library="manami")
        schema = writer.register_schema(
            name=SCHEMA_NAME, encoding="jsonschema", data=msgspec.json.encode(msgspec.json.schema(BusMessage))
        )
        channels: dict[str, int] = {}
        with stop_on_signals() as stop, open_session(config.bus) as session:
            session.declare_subscriber(key, zenoh.handlers.Callback(callback, indirect=False))
            print(f"manami record: recording {key} to {args.file}", file=sys.stderr, flush=True)
            while not stop.is_set() and (not args.count or written < args.count):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                try:
                    topic, stamp, data = inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                channel = channels.get(topic)
                if channel is None:
                    channel = channels[topic] = writer.register_channel(
                        topic=topic, message_encoding="json", schema_id=schema
                    )
                writer.add_message(channel, log_time=stamp, data=data, publish_time=stamp, sequence=written)
                written += 1
        writer.finish()
    print(f"manami record: {written} messages on {len(channels)} keys to {args.file}"
          + (f"; {bad} payloads were not manami messages" if bad else ""), file=sys.stderr)
    return 0
