"""The router's settings (config section ``[router]``): composed into the robot's Config by
services/config.py; ``manami up`` reads them too (where its router listens). Pure: no bus."""

from __future__ import annotations

from typing import Protocol

import msgspec

from services.common.config import RobotConfig


class RouterSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    access_control: str = ""  # "": made from the service table (services/certs/acl.py)
    connect: tuple[str, ...] = ()  # other routers to mesh with


class RouterConfig(RobotConfig, Protocol):
    """What the router reads of the configuration."""

    @property
    def router(self) -> RouterSettings: ...
