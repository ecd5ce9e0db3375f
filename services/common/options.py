"""Checks for back-end options: a back-end is built as ``cls(**options)`` from its config table.

Every check raises ``OptionError`` naming the back-end, the option and what is wrong with it.
"""

from __future__ import annotations

from collections.abc import Collection

from protocol.errors import Permanent


class OptionError(ValueError, Permanent):
    """A back-end option that cannot be used; the message names the back-end and the option."""


def positive(owner: str, name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise OptionError(f"{owner}: option {name!r} must be a number above 0, not {value!r}")
    return float(value)


def at_least(owner: str, name: str, value: float, low: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= low:
        raise OptionError(f"{owner}: option {name!r} must be a number of at least {low}, not {value!r}")
    return float(value)


def between(owner: str, name: str, value: float, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
        raise OptionError(f"{owner}: option {name!r} must be a number from {low} to {high}, not {value!r}")
    return float(value)


def whole(owner: str, name: str, value: int, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise OptionError(f"{owner}: option {name!r} must be a whole number of at least {low}, not {value!r}")
    return value


def one_of(owner: str, name: str, value: str, choices: Collection[str]) -> str:
    if value not in choices:
        raise OptionError(f"{owner}: option {name!r} must be one of {sorted(choices)}, not {value!r}")
    return value


def device_choice(owner: str, name: str, value: int | str | None) -> int | str | None:
    """A device given by index, by (part of) its name, or ``None`` for the system default."""
    if value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
        return value
    if isinstance(value, str) and value.strip():
        return value
    raise OptionError(f"{owner}: option {name!r} must be a device index, a device name or absent, not {value!r}")
