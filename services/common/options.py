"""Back-end options: each back-end class declares ``Options``, a ``BackendOptions`` struct of its
``[<service>.options]`` table (names, types, defaults, and the bounds ``Meta`` can say), and is built
as ``cls(options, **provided)`` (services.common.service.make_backend).

``read_options`` turns a table into the struct; the checks a type cannot say (a choice among
names, a device, one option against another) stay in the back-end, with the helpers below. Every
check raises ``OptionError`` naming the back-end, the option and what is wrong with it.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Mapping
from typing import Annotated, Any, TypeVar

import msgspec
import msgspec.inspect

from protocol.errors import Permanent


class OptionError(ValueError, Permanent):
    """A back-end option that cannot be used; the message names the back-end and the option."""


class BackendOptions(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """What every back-end's ``Options`` is: frozen, and an option it does not know is an error."""


#: a number above 0
Positive = Annotated[float, msgspec.Meta(gt=0)]
#: a number of 0 or more
NotNegative = Annotated[float, msgspec.Meta(ge=0)]
#: a whole number of 1 or more
Count = Annotated[int, msgspec.Meta(ge=1)]

#: a GPIO pin: its number or its name (``check_pin`` refuses a negative number)
Pin = int | str

S = TypeVar("S", bound=msgspec.Struct)

#: the words for a bound of a number, as an option's check says it
_BOUNDS = (("gt", "above"), ("ge", "of at least"), ("lt", "below"), ("le", "of at most"))


def _what_it_takes(kind: msgspec.inspect.Type) -> str:
    """A field's type in words: ``a number above 0 and below 1``, ``a whole number or a string``."""
    if isinstance(kind, msgspec.inspect.UnionType):
        return " or ".join(_what_it_takes(part) for part in kind.types)
    if isinstance(kind, msgspec.inspect.FloatType | msgspec.inspect.IntType):
        words = "a number" if isinstance(kind, msgspec.inspect.FloatType) else "a whole number"
        bounds = [f"{said} {getattr(kind, bound):g}" for bound, said in _BOUNDS if getattr(kind, bound) is not None]
        return " ".join([words, " and ".join(bounds)]) if bounds else words
    if isinstance(kind, msgspec.inspect.StrType):
        return "a non-empty string" if kind.min_length else "a string"
    if isinstance(kind, msgspec.inspect.BoolType):
        return "true or false"
    if isinstance(kind, msgspec.inspect.NoneType):
        return "absent"
    return type(kind).__name__.removesuffix("Type").lower()


def read_options(owner: str, kind: type[S], table: Mapping[str, Any]) -> S:
    """``table`` (a config's ``[<service>.options]``) as ``kind``; ``owner`` names the back-end.

    An unknown option is named with every one it takes; a wrong value with what it must be."""
    fields = kind.__struct_fields__
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise OptionError(f"{owner} has no option {', '.join(map(repr, unknown))}; it takes {sorted(fields)}")
    try:
        return msgspec.convert(dict(table), kind)
    except msgspec.ValidationError as exc:
        where = re.search(r"at `\$\.(\w+)", str(exc))
        if where is None or where[1] not in fields:
            raise OptionError(f"{owner}: {exc}") from None
        name = where[1]
        info = msgspec.inspect.type_info(kind)
        assert isinstance(info, msgspec.inspect.StructType)
        field = next(field for field in info.fields if field.name == name)
        raise OptionError(
            f"{owner}: option {name!r} must be {_what_it_takes(field.type)}, not {table[name]!r}"
        ) from None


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


def check_pin(owner: str, name: str, pin: Pin) -> Pin:
    if isinstance(pin, bool) or not isinstance(pin, int | str) or (isinstance(pin, int) and pin < 0):
        raise OptionError(f"{owner}: option {name!r} must be a GPIO pin number or name, not {pin!r}")
    return pin
