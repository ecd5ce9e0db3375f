"""What the bus tools share: the flags to join the bus, the decoder for any manami message."""

from __future__ import annotations

import argparse
from typing import Any

from protocol.codec import decode_checked
from protocol.messages import BusMessage
from services.common.config import Config, config_from_args
from services.common.service import add_service_arguments, service_overrides


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    add_service_arguments(parser)


def tool_config(args: argparse.Namespace) -> Config:
    """The config a tool joins the bus with: a client of the router unless ``--mode`` says otherwise.

    A short-lived peer can put before the peer mesh has formed around it; a client's messages go
    through the router from its first put.
    """
    overrides = service_overrides(args)
    overrides["bus.mode"] = args.mode or "client"
    return config_from_args(args, overrides)


def decode_any(payload: bytes) -> Any:
    """Any manami message (raises ``BadPayload``)."""
    return decode_checked(payload, BusMessage)
