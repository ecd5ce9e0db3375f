"""What the bus tools share: the flags to join the bus, the decoder for any manami message, and the
gate that keeps raw media (a person's face or voice: ``protocol.messages.RAW_MEDIA_TYPES``) out.

Raw media passes a tool only when both the command asks (``--include-media``) and the participant
whose session it is consented to recording (``--participant P --study DIR``: their participant.json).
The tool is told whose session it is rather than guessing it from the bus: a recording belongs to
one participant's session (``data/study/recordings/P.mcap``), and the experimenter who starts it
says whose; consent is read when the tool starts, so a withdrawal holds from the next recording.
"""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Any

import msgspec

from protocol.codec import decode_checked
from protocol.messages import RAW_MEDIA_TYPES, BusMessage, Message, is_raw_media
from services.config import Config, config_from_args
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
        help=f"pass raw media on too (a person's face or voice: {RAW_MEDIA_NAMES}), for a --participant who "
        "consented to its recording; left out by default",
    )
    parser.add_argument(
        "--participant",
        metavar="P",
        help="with --include-media: whose session this is (their participant.json in --study must give recording)",
    )
    parser.add_argument(
        "--study", default="data/study", help="with --participant: their study folder (default: data/study)"
    )


def media_gate(args: argparse.Namespace) -> MediaGate:
    """The gate of a tool's flags: raw media passes only when both ``--include-media`` asks and
    ``--participant`` consented to recording (services/common/consent.py); asked for someone who
    did not, or for nobody, the tool refuses to start (ValueError, one line)."""
    from services.common.consent import media_decision

    if not args.include_media:
        if args.participant is not None:
            raise ValueError("--participant names whose media --include-media passes on; without it, give neither")
        return MediaGate(False)
    scopes = None
    if args.participant is not None:
        from services.experiments.study import load_added

        entry = load_added(args.study, args.participant)
        scopes = entry.consent if entry is not None else None
    refused = media_decision(True, scopes, args.participant)
    if refused is not None:
        raise ValueError(refused)
    return MediaGate(True, participant=args.participant)


class MediaGate:
    """Leaves raw-media messages out unless ``include_media``; counts what it left out.

    Frames are decoded before they are known to be frames (the type is in the payload), then dropped:
    nothing of them is printed, written or served."""

    def __init__(self, include_media: bool, participant: str | None = None) -> None:
        self.include_media = include_media
        self.participant = participant  # whose consent to recording lets it pass (``media_gate``)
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
            whose = f" ({self.participant} consented to its recording)" if self.participant else ""
            return f"{tool}: --include-media: raw media ({RAW_MEDIA_NAMES}) is passed on too{whose}"
        return f"{tool}: raw media ({RAW_MEDIA_NAMES}) is left out; --include-media passes it on"

    def summary(self, tool: str) -> str | None:
        """The line a tool says at its end when it left something out."""
        if not self.left_out:
            return None
        return f"{tool}: left out {self.left_out} raw-media messages ({RAW_MEDIA_NAMES}); --include-media keeps them"
