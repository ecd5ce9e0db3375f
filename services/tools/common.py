"""What the bus tools share: the flags to join the bus, the decoder for any manami message, and the
gate that keeps raw media (a person's face or voice: ``protocol.messages.RAW_MEDIA_TYPES``) out."""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Any

import msgspec

from protocol.codec import decode_checked
from protocol.messages import RAW_MEDIA_TYPES, BusMessage, Message, is_raw_media
from services.common.config import Config, config_from_args
from services.common.service import add_service_arguments, service_overrides


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    add_service_arguments(parser)


def tool_config(args: argparse.Namespace) -> Config:
    """The config a tool joins the bus with: a client of the router unless ``--mode`` says otherwise.

    A short-lived peer can put before the peer mesh has formed around it; a client's messages go
    through the router from its first put. With no endpoint given (``--connect``, ``bus.connect``)
    the tool joins the router of this machine (``router.listen``, where ``manami up`` starts it), or
    says that none is there. It says on stderr which endpoint it joined.
    """
    overrides = service_overrides(args)
    overrides["bus.mode"] = args.mode or "client"
    return joining(config_from_args(args, overrides), f"manami {getattr(args, 'command', 'tool')}")


def joining(config: Config, tool: str) -> Config:
    """``config`` as ``tool`` joins the bus with it: its ``bus.connect``, or else the router of this
    machine (``router.listen``) when one answers there; RuntimeError when none does."""
    from services.up.processes import connect_endpoint, local_router

    if config.bus.connect:
        print(f"{tool}: joining {', '.join(config.bus.connect)}", file=sys.stderr, flush=True)
        return config
    default = connect_endpoint(config.router.listen[0])
    found = local_router(config.router.listen[0])
    if found is None:
        raise RuntimeError(
            f"no --connect given and no router answers at {default} (this machine's, router.listen): "
            "start the robot (`manami up`) or give the router's endpoint with --connect ENDPOINT"
        )
    print(f"{tool}: joining the local router at {found} (no --connect given)", file=sys.stderr, flush=True)
    return msgspec.structs.replace(config, bus=msgspec.structs.replace(config.bus, connect=(found,)))


def decode_any(payload: bytes) -> Any:
    """Any manami message (raises ``BadPayload``)."""
    return decode_checked(payload, BusMessage)


#: the raw-media types by name, for the tools' help and messages: "CameraFrame"
RAW_MEDIA_NAMES = ", ".join(sorted(kind.__name__ for kind in RAW_MEDIA_TYPES))


def add_media_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--include-media",
        action="store_true",
        help=f"pass raw media on too (a person's face or voice: {RAW_MEDIA_NAMES}); left out by default",
    )


class MediaGate:
    """Leaves raw-media messages out unless ``include_media``; counts what it left out.

    Frames are decoded before they are known to be frames (the type is in the payload), then dropped:
    nothing of them is printed, written or served."""

    def __init__(self, include_media: bool) -> None:
        self.include_media = include_media
        self.left_out = 0
        self._lock = threading.Lock()  # Zenoh's callbacks may run on more than one thread

    def passes(self, message: Message) -> bool:
        if self.include_media or not is_raw_media(message):
            return True
        with self._lock:
            self.left_out += 1
        return False

    def announcement(self, tool: str) -> str:
        """The line a tool says when it starts."""
        if self.include_media:
            return f"{tool}: --include-media: raw media ({RAW_MEDIA_NAMES}) is passed on too"
        return f"{tool}: raw media ({RAW_MEDIA_NAMES}) is left out; --include-media passes it on"

    def summary(self, tool: str) -> str | None:
        """The line a tool says at its end when it left something out."""
        if not self.left_out:
            return None
        return f"{tool}: left out {self.left_out} raw-media messages ({RAW_MEDIA_NAMES}); --include-media keeps them"
