"""The simulated participant's settings (config section ``[participant]``) and its person model's
parameters (documented in services/participant/person.py): composed into the robot's Config by
services/config.py. Pure: no bus, no model.
"""

from __future__ import annotations

from typing import Annotated, Protocol

import msgspec

from services.common.config import RobotConfig

_Unit = Annotated[float, msgspec.Meta(ge=0, le=1)]


class PersonParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Documented in services/participant/person.py; defaults give a person who is bored in a few repeats."""

    preferences: tuple[_Unit, ...] | None = None  # None: drawn from the seed, uniform in [0.15, 1]
    category_boredom: _Unit = 0.25
    action_boredom: _Unit = 0.45
    recovery: _Unit = 0.8
    noise: Annotated[float, msgspec.Meta(ge=0)] = 0.08
    max_talk_windows: Annotated[int, msgspec.Meta(ge=1)] = 4
    near_cm: Annotated[float, msgspec.Meta(gt=0)] = 15.0
    far_cm: Annotated[float, msgspec.Meta(gt=0)] = 120.0
    distance_noise_cm: Annotated[float, msgspec.Meta(ge=0)] = 8.0


class ParticipantSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    seed: int | None = 1
    paced: bool = False
    person: PersonParams = PersonParams()


class ParticipantConfig(RobotConfig, Protocol):
    """What the simulated participant reads of the configuration."""

    @property
    def participant(self) -> ParticipantSettings: ...
