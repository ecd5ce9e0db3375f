"""``manami replay FILE``: publish the messages of an MCAP recording again, on their keys.

Timing is kept (``--speed 2`` plays twice as fast, ``--speed 0`` as fast as possible). Messages are
decoded from the recording's JSON and published in the bus's own encoding, so services hear them
exactly as they heard the originals. ``--key`` replays only the keys that match a pattern.
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
import time

from protocol.codec import decode_checked, encode
from protocol.bus import wait_matched
from protocol.messages import BusMessage
from services.common.service import setup_logging, stop_on_signals
from services.tools.common import add_bus_arguments, tool_config


def read_recording(path: str) -> list[tuple[str, int, object]]:
    """``(key, log_time_ns, message)`` of every message in an MCAP recording, in time order."""
    import msgspec
    from mcap.reader import make_reader

    from protocol.codec import decode_json

    messages = []
    try:
        handle = open(path, "rb")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the recording: {exc.strerror}") from None
    with handle:
        for _schema, channel, record in make_reader(handle).iter_messages(log_time_order=True):
            try:
                messages.append((channel.topic, record.log_time, decode_json(record.data, BusMessage)))
            except msgspec.DecodeError as exc:
                raise ValueError(f"{path}: a message on {channel.topic} is not a manami message: {exc}") from None
    return messages


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP file written by manami record")
    add_bus_arguments(parser)
    parser.add_argument("--speed", type=float, default=1.0, help="time factor (default 1; 0: no waiting)")
    parser.add_argument("--key", default="*", help="glob on the keys to replay (default: all)")
    parser.add_argument(
        "--match-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="wait up to S seconds for a subscriber on each key before its first put",
    )


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocol.bus import open_session

    setup_logging()
    # the file first: a missing or damaged recording is what is wrong, whether a router runs or not
    messages = [m for m in read_recording(args.file) if fnmatch.fnmatchcase(m[0], args.key)]
    config = tool_config(args)
    sent = 0
    with stop_on_signals() as stop, open_session(config.bus) as session:
        publishers: dict[str, zenoh.Publisher] = {}
        first = messages[0][1] if messages else 0
        started = time.monotonic()
        for key, stamp, message in messages:
            if args.speed > 0 and stop.wait(max(0.0, started + (stamp - first) / 1e9 / args.speed - time.monotonic())):
                break
            publisher = publishers.get(key)
            if publisher is None:
                publisher = publishers[key] = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK
                )
                wait_matched(publisher, args.match_timeout, stop)
            payload = encode(message)
            decode_checked(payload, BusMessage)  # what was recorded is valid; a damaged file fails here
            publisher.put(payload)
            sent += 1
    print(f"manami replay: {sent} of {len(messages)} messages from {args.file}", file=sys.stderr)
    return 0
