"""motion's settings (config section ``[motion]``): composed into the robot's Config by
services/config.py. Pure: no bus, no servo."""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.common.config import ServiceSettings


class MotionSettings(ServiceSettings, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """motion's safety (besides its back-end): the arms go to rest when the service stops, when the
    learner's liveliness token goes, and ``idle_rest`` seconds after the last action command."""

    idle_rest: Annotated[float, msgspec.Meta(ge=0)] = 30.0  # 0: never for idleness
