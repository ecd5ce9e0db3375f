"""``manami foxglove``: a live session in Foxglove or Lichtblick, over Foxglove's WebSocket protocol.

    manami foxglove [--port 8765] [--listen 0.0.0.0] [--all-robots]

Starts ``foxglove.start_server`` (foxglove-sdk, the ``foxglove`` extra) on loopback unless
``--listen`` names another address, and bridges every key of the robot (or of every robot) to a
channel of its own message type's schema. Open it in Foxglove or Lichtblick: "Open connection",
"Foxglove WebSocket", ``ws://HOST:PORT``. The rules (channels, Log lines, services) are in
``services.foxglove.bridge``. Raw media (camera frames: a child's face) is not bridged unless
``--include-media`` is given.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys
from typing import Any

from protocol import keys
from protocol.codec import BadPayload, encode_json
from protocol.messages import ControlCommand
from protocol.schemas import MESSAGE_ENCODING, SCHEMA_ENCODING, schema_bytes, schema_name
from services.common.config import add_config_arguments
from services.config import config_from_args
from services.common.service import setup_logging, stop_on_signals
from services.foxglove.bridge import (
    ALL_ROBOTS,
    LOG_TOPIC,
    REQUEST_SCHEMA,
    SERVICES,
    BadServiceCall,
    LogLine,
    Presence,
    control_of_call,
    response_of,
    step_log_lines,
)
from services.tools.common import add_media_argument, media_gate, decode_any, joining

log = logging.getLogger("manami.foxglove")
MISSING = (
    "manami foxglove needs the foxglove extra (foxglove-sdk): "
    "pip install 'manami[foxglove]', or make setup in a checkout"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", help="Zenoh endpoint to connect to (bus.connect)"
    )
    parser.add_argument("--mode", choices=["auto", "peer", "client"], help="Zenoh mode (default: client)")
    parser.add_argument(
        "--listen",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="address the WebSocket server listens on (default: 127.0.0.1, this machine only; "
        "0.0.0.0 opens it to the network)",
    )
    parser.add_argument("--port", type=int, default=8765, help="WebSocket port (default: 8765; 0: any free port)")
    parser.add_argument(
        "--all-robots", action="store_true", help="bridge every robot on the bus, not just the config's"
    )
    add_media_argument(parser)


def run(args: argparse.Namespace) -> int:
    try:
        import foxglove
        from foxglove.messages import Log, LogLevel, Timestamp
        from foxglove.websocket import Capability, MessageSchema, Service, ServiceRequest, ServiceSchema
    except ImportError:
        raise RuntimeError(MISSING) from None
    import msgspec
    import zenoh

    from protocol.bus import TypedPublisher, open_session
    from protocol.schemas import key_types

    setup_logging()
    media = media_gate(args)  # refused before it joins the bus
    # with no --connect, the router of this machine, as every bus tool (its --listen is the WebSocket's)
    config = joining(
        config_from_args(args, {"bus.connect": args.connect, "bus.mode": args.mode or "client"}), "manami foxglove"
    )
    bridged = ALL_ROBOTS if args.all_robots else config.robot
    inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
    context = foxglove.Context()
    channels: dict[tuple[str, type], foxglove.Channel] = {}
    log_channel = foxglove.channels.LogChannel(LOG_TOPIC, context=context)
    presence = Presence()

    def channel_for(topic: str, kind: type) -> foxglove.Channel:
        channel = channels.get((topic, kind))
        if channel is None:
            schema = foxglove.Schema(name=schema_name(kind), encoding=SCHEMA_ENCODING, data=schema_bytes(kind))
            channel = channels[(topic, kind)] = foxglove.Channel(
                topic, schema=schema, message_encoding=MESSAGE_ENCODING, context=context
            )
        return channel

    def write_log(line: LogLine) -> None:
        log_channel.log(
            Log(
                timestamp=Timestamp.from_epoch_secs(line.time),
                level=getattr(LogLevel, line.level),
                message=line.message,
                name=line.name,
            )
        )

    with stop_on_signals() as stop, open_session(config.bus) as session:
        publishers: dict[str, TypedPublisher] = {}

        def handle_call(request: ServiceRequest) -> bytes:
            # a raised exception becomes the call's error message in Foxglove's Service Call panel
            try:
                key, command = control_of_call(request.service_name, request.payload, bridged)
            except BadServiceCall as exc:
                raise ValueError(str(exc)) from None
            publisher = publishers.get(key)
            if publisher is None:
                publisher = publishers[key] = TypedPublisher(session, key)
            publisher.put(command)
            log.info("sent %s to %s", command.command, key)
            return response_of(command)

        request_schema = MessageSchema(
            encoding="json",
            schema=foxglove.Schema(
                name="manami.ServiceCall", encoding=SCHEMA_ENCODING, data=msgspec.json.encode(REQUEST_SCHEMA)
            ),
        )
        response_schema = MessageSchema(
            encoding="json",
            schema=foxglove.Schema(
                name=schema_name(ControlCommand), encoding=SCHEMA_ENCODING, data=schema_bytes(ControlCommand)
            ),
        )
        services = [
            Service(
                name,
                schema=ServiceSchema(f"manami.{name}", request=request_schema, response=response_schema),
                handler=handle_call,
            )
            for name in SERVICES
        ]
        # the data keys of the robot are advertised at once, so a viewer can subscribe before the first step
        if bridged != ALL_ROBOTS:
            for topic, kind in key_types(bridged).items():
                channel_for(topic, kind)
        try:
            server = foxglove.start_server(
                name=f"manami {bridged if bridged != ALL_ROBOTS else 'all robots'}",
                host=args.listen,
                port=args.port,
                capabilities=[Capability.Services],
                supported_encodings=["json"],
                services=services,
                context=context,
            )
        except RuntimeError as exc:
            raise RuntimeError(
                f"cannot serve WebSocket on {args.listen}:{args.port} ({exc}); choose another --port or --listen"
            ) from None

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                message = decode_any(sample.payload.to_bytes())
            except BadPayload:
                return  # not a manami message: nothing to show
            if media.passes(message):
                inbox.put((str(sample.key_expr), message))

        def on_alive(sample: zenoh.Sample) -> None:
            inbox.put((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        prefix = f"{keys.ROOT}/*" if bridged == ALL_ROBOTS else keys.prefix(bridged)
        session.declare_subscriber(f"{prefix}/**", zenoh.handlers.Callback(on_sample, indirect=False))
        session.liveliness().declare_subscriber(
            f"{prefix}/*/alive", zenoh.handlers.Callback(on_alive, indirect=False), history=True
        )
        print(f"manami foxglove: serving {prefix}/** on ws://{args.listen}:{server.port}", file=sys.stderr, flush=True)
        print(media.announcement("manami foxglove"), file=sys.stderr, flush=True)
        try:
            while not stop.is_set():
                try:
                    topic, item = inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                if isinstance(item, bool):
                    if keys.robot_of_key(topic):  # a token whose robot segment is no robot id names no robot
                        write_log(presence.change(topic, item))
                    continue
                channel_for(topic, type(item)).log(encode_json(item))
                for line in step_log_lines(topic, item):
                    write_log(line)
        finally:
            server.stop()
    left_out = media.summary("manami foxglove")
    if left_out:
        print(left_out, file=sys.stderr)
    return 0
