"""The simulated participant: a person model that responds to actions and gets bored."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from services.participant.person import Response, SimulatedPerson
    from services.participant.settings import PersonParams

__all__ = ["PersonParams", "Response", "SimulatedPerson"]

#: loaded on first use, so a process that needs only the settings (through services/common/config.py)
#: loads no person model
_HOME = {"PersonParams": "settings", "Response": "person", "SimulatedPerson": "person"}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
