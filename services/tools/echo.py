"""``manami echo KEY``: print every message on KEY, decoded, one JSON line a message.

Raw media (camera frames) is left out unless ``--include-media`` is given (``services.tools.common``).

KEY is a Zenoh key expression; one that does not start with ``manami/`` is taken inside the robot
(``learner/step`` is ``manami/<robot>/learner/step``; ``**`` is everything of the robot). Each line is
``<key> <message as JSON>``; a payload that is not a manami message is counted and reported on stderr.
"""

from __future__ import annotations

import argparse
import queue
import sys

from protocol import keys
from protocol.codec import BadPayload, encode_json
from services.common.service import setup_logging, stop_on_signals
from services.tools.common import add_bus_arguments, add_media_argument, media_gate, decode_any, tool_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", metavar="KEY", help="key expression, e.g. learner/step or '**'")
    add_bus_arguments(parser)
    parser.add_argument("--count", type=int, default=0, help="stop after N messages (default: 0, never)")
    parser.add_argument("--timeout", type=float, default=0.0, help="stop after this many seconds (default: never)")
    add_media_argument(parser)


def run(args: argparse.Namespace) -> int:
    import time

    import zenoh

    from protocol.bus import open_session

    setup_logging()
    media = media_gate(args)  # refused before it joins the bus
    config = tool_config(args)
    key = keys.absolute(config.robot, args.key)
    if args.key == "**":
        key = keys.everything(config.robot)
    lines: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    bad = 0

    def callback(sample: zenoh.Sample) -> None:
        nonlocal bad
        where = str(sample.key_expr)
        try:
            message = decode_any(sample.payload.to_bytes())
        except BadPayload as exc:
            bad += 1
            print(f"manami echo: {where}: not a manami message: {exc}", file=sys.stderr, flush=True)
            return
        if media.passes(message):
            lines.put(where.encode() + b" " + encode_json(message) + b"\n")

    shown = 0
    deadline = time.monotonic() + args.timeout if args.timeout else None
    with stop_on_signals() as stop, open_session(config.bus) as session:
        session.declare_subscriber(key, zenoh.handlers.Callback(callback, indirect=False))
        print(f"manami echo: listening on {key}", file=sys.stderr, flush=True)
        print(media.announcement("manami echo"), file=sys.stderr, flush=True)
        while not stop.is_set() and (not args.count or shown < args.count):
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                line = lines.get(timeout=0.1)
            except queue.Empty:
                continue
            sys.stdout.buffer.write(line)
            sys.stdout.buffer.flush()
            shown += 1
    if bad:
        print(f"manami echo: {bad} payloads were not manami messages", file=sys.stderr)
    left_out = media.summary("manami echo")
    if left_out:
        print(left_out, file=sys.stderr)
    return 0
