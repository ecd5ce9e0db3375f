"""``manami up``'s settings (config section ``[up]``): composed into the robot's Config by
services/config.py. Pure: no process."""

from __future__ import annotations

from typing import Annotated

import msgspec

from protocol.services import SERVICE_NAMES, UP_SERVICES


class UpSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    services: tuple[str, ...] = UP_SERVICES
    stop_timeout: Annotated[float, msgspec.Meta(gt=0)] = 5.0

    def __post_init__(self) -> None:
        unknown = [s for s in self.services if s not in SERVICE_NAMES]
        if unknown:
            raise ValueError(f"services: unknown services {unknown}; expected some of {list(SERVICE_NAMES)}")
