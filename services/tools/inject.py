"""``manami inject SCRIPT``: publish a script of timed, typed messages, standing in for any service.

A script is a TOML file::

    alive = ["audio", "range", "vision"]   # liveliness tokens to hold, as if these services were up
    hold = 2.0                              # seconds to keep them after the last message (default 1)

    [[message]]
    at = 0.0                 # seconds after the start (the tokens are declared first)
    key = "audio/talk"       # inside manami/<robot>/ unless it starts with manami/
    type = "talk"            # the message's tag; its fields follow (robot defaults to the config's)
    step = 1
    seconds = 9.0

    [[message]]              # a raw payload instead of a message: for tests of bad input
    at = 0.1
    key = "range/distance"
    raw_hex = "c1"           # or raw = "some text"

Before the first put on a key, inject waits (up to ``--match-timeout``) until a subscriber matches
it, so nothing is published into the void while the network is still forming. A message that is
not valid is refused before anything is sent, with the entry's number and the field.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import msgspec

from protocol import keys
from protocol.codec import encode
from protocol.bus import wait_matched
from protocol.messages import BusMessage
from services.common.service import setup_logging, stop_on_signals
from services.tools.common import add_bus_arguments, tool_config


class ScriptError(ValueError):
    """A script that cannot be sent; names the file, the entry and the fault."""


class ScriptEntry(msgspec.Struct, frozen=True):
    at: float
    key: str
    payload: bytes


class Script(msgspec.Struct, frozen=True):
    alive: tuple[str, ...]
    hold: float
    entries: tuple[ScriptEntry, ...]


def parse_script(text: str, robot: str, source: str = "<script>") -> Script:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScriptError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - {"alive", "hold", "message"})
    if unknown:
        raise ScriptError(f"{source}: unknown top-level fields {unknown} (expected alive, hold, message)")
    alive = raw.get("alive", [])
    if not isinstance(alive, list) or any(s not in keys.PUBLISHERS for s in alive):
        raise ScriptError(f"{source}: alive: expected a list of {list(keys.PUBLISHERS)}, got {alive!r}")
    hold = raw.get("hold", 1.0)
    if not isinstance(hold, int | float) or hold < 0:
        raise ScriptError(f"{source}: hold: expected seconds >= 0, got {hold!r}")
    entries = []
    for number, item in enumerate(raw.get("message", [])):
        where = f"{source}: message[{number}]"
        item = dict(item)
        at, key = item.pop("at", 0.0), item.pop("key", None)
        if not isinstance(at, int | float) or at < 0:
            raise ScriptError(f"{where}: at: expected seconds >= 0, got {at!r}")
        if not isinstance(key, str) or not key:
            raise ScriptError(f"{where}: key: missing")
        if "raw" in item or "raw_hex" in item:
            try:
                payload = bytes.fromhex(item["raw_hex"]) if "raw_hex" in item else str(item["raw"]).encode()
            except ValueError as exc:
                raise ScriptError(f"{where}: raw_hex: {exc}") from None
        else:
            item.setdefault("robot", robot)
            try:
                payload = encode(msgspec.convert(item, BusMessage))
            except msgspec.ValidationError as exc:
                raise ScriptError(f"{where}: {exc}") from None
        entries.append(ScriptEntry(at=float(at), key=keys.absolute(robot, key), payload=payload))
    entries.sort(key=lambda e: e.at)
    return Script(alive=tuple(alive), hold=float(hold), entries=tuple(entries))


def load_script(path: str | Path, robot: str) -> Script:
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScriptError(f"{file}: cannot read the script: {exc.strerror}") from None
    return parse_script(text, robot, str(file))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("script", metavar="SCRIPT", help="TOML script of timed messages")
    add_bus_arguments(parser)
    parser.add_argument(
        "--match-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="wait up to S seconds for a subscriber on each key before its first put (default 5)",
    )


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocol.bus import declare_alive, open_session

    setup_logging()
    config = tool_config(args)
    script = load_script(args.script, config.robot)
    with stop_on_signals() as stop, open_session(config.bus) as session:
        tokens = [declare_alive(session, config.robot, service) for service in script.alive]
        print(f"manami inject: joined the bus; sending {len(script.entries)} messages", file=sys.stderr, flush=True)
        publishers: dict[str, Any] = {}
        started = time.monotonic()
        sent = unmatched = 0
        for entry in script.entries:
            if stop.wait(max(0.0, started + entry.at - time.monotonic())):
                break
            publisher = publishers.get(entry.key)
            if publisher is None:
                publisher = session.declare_publisher(entry.key, congestion_control=zenoh.CongestionControl.BLOCK)
                publishers[entry.key] = publisher
                if not wait_matched(publisher, args.match_timeout, stop) and not stop.is_set():
                    unmatched += 1
                    print(f"manami inject: nobody listens on {entry.key}; sending anyway", file=sys.stderr)
            publisher.put(entry.payload)
            sent += 1
        stop.wait(script.hold)
        for token in tokens:
            token.undeclare()
    print(f"manami inject: sent {sent} of {len(script.entries)} messages", file=sys.stderr)
    return 0
