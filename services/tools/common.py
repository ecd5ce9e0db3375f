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
    return config_from_args(args, service_overrides(args))


def decode_any(payload: bytes) -> Any:
    """Any manami message (raises ``BadPayload``)."""
    return decode_checked(payload, BusMessage)
