"""What the bus tools share: the flags to join the bus, the decoder for any manami message."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import msgspec

from protocol.codec import decode_checked
from protocol.messages import BusMessage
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
