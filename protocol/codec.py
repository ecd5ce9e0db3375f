"""The one codec: msgpack on the bus, JSON lines on disk; encoders and decoders built once, reused."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from itertools import chain
from math import isfinite
from typing import Any

import msgspec
import msgspec.inspect as mi

_msgpack_encoder = msgspec.msgpack.Encoder()
_json_encoder = msgspec.json.Encoder()


def encode(message: Any) -> bytes:
    """Encode a message for the bus (MessagePack)."""
    return _msgpack_encoder.encode(message)


def encode_json(message: Any) -> bytes:
    """Encode a message as one JSON document (no trailing newline)."""
    return _json_encoder.encode(message)


@cache
def decoder_for(kind: Any) -> msgspec.msgpack.Decoder[Any]:
    """The shared MessagePack decoder for ``kind`` (a Struct type or a Union of them)."""
    return msgspec.msgpack.Decoder(kind)


@cache
def _json_decoder(kind: Any) -> msgspec.json.Decoder[Any]:
    return msgspec.json.Decoder(kind)


def decode_json(data: bytes | str, kind: Any) -> Any:
    """Decode one JSON document into ``kind``; raises ``msgspec.ValidationError``/``DecodeError``."""
    return _json_decoder(kind).decode(data)


class BadPayload(ValueError):
    """A payload that does not decode to a valid message; the text says what is wrong with it."""


#: the largest bus payload any service accepts: the biggest real message (a step record, a status
#: reply) is under 2 KiB; a larger one is refused before it is decoded, so megabytes of a huge
#: string or list cost no decoding and no copy in any service
MAX_PAYLOAD = 64 * 1024


#: where a decoded value holds NaN or inf: ``(path, value)`` (``""`` the value itself), else None
Finder = Callable[[Any], "tuple[str, float] | None"]


def _non_finite_float(value: Any) -> tuple[str, float] | None:
    return ("", value) if value.__class__ is float and not isfinite(value) else None


def _bounded(info: mi.FloatType) -> bool:
    """A float with a lower and an upper bound: msgspec itself refuses NaN (no bound holds) and inf."""
    return (info.ge is not None or info.gt is not None) and (info.le is not None or info.lt is not None)


# A sum of floats is finite only if every one of them is (NaN and inf carry through a sum): one C loop
# clears a sequence; only a sum that is not finite (one of them is, or finite values summing past
# 1.8e308) is searched item by item.
def _in_floats(value: Any) -> tuple[str, float] | None:
    """A sequence of plain floats (an arm pose)."""
    if isfinite(sum(value)):
        return None
    return next(((f"[{i}]", item) for i, item in enumerate(value) if not isfinite(item)), None)


def _in_float_rows(value: Any) -> tuple[str, float] | None:
    """A sequence of sequences of plain floats (a cue's poses)."""
    if isfinite(sum(chain.from_iterable(value))):
        return None
    return _in_items(_in_floats)(value)


def _in_items(find: Finder) -> Finder:
    def finder(value: Any) -> tuple[str, float] | None:
        for index, item in enumerate(value):
            found = find(item)
            if found is not None:
                return f"[{index}]{found[0]}", found[1]
        return None

    return finder


def _in_fixed_items(finds: tuple[tuple[int, Finder], ...]) -> Finder:
    def finder(value: Any) -> tuple[str, float] | None:
        for index, find in finds:
            found = find(value[index])
            if found is not None:
                return f"[{index}]{found[0]}", found[1]
        return None

    return finder


def _in_dict(find_key: Finder | None, find_value: Finder | None) -> Finder:
    def finder(value: Any) -> tuple[str, float] | None:
        for key, item in value.items():
            found = (find_key and find_key(key)) or (find_value and find_value(item))
            if found is not None:
                return f"[{key!r}]{found[0]}", found[1]
        return None

    return finder


def _in_union(finds: tuple[Finder, ...]) -> Finder:
    def finder(value: Any) -> tuple[str, float] | None:
        for find in finds:
            found = find(value)
            if found is not None:
                return found
        return None

    return finder


def _anything(value: Any) -> tuple[str, float] | None:
    """An ``Any`` field: whatever msgpack decoded (lists, dicts, floats)."""
    if isinstance(value, float):
        return _non_finite_float(value)
    if isinstance(value, list | tuple):
        return _in_items(_anything)(value)
    if isinstance(value, dict):
        return _in_dict(_anything, _anything)(value)
    return None


def _all_floats(info: mi.Type) -> bool:
    """A tuple or sequence of plain floats (no None among them), not all of them bounded."""
    if isinstance(info, mi.TupleType):
        items = info.item_types
    elif isinstance(info, mi.VarTupleType | mi.ListType):
        items = (info.item_type,)
    else:
        return False
    return all(isinstance(t, mi.FloatType) for t in items) and not all(map(_bounded, items))  # type: ignore[arg-type]


def _finder(info: mi.Type) -> Finder | None:
    """What finds a non-finite float in a value of ``info``; None: no value of it can hold one."""
    if isinstance(info, mi.FloatType):
        return None if _bounded(info) else _non_finite_float
    if isinstance(info, mi.StructType):
        return _struct_finder(info.cls)
    if isinstance(info, mi.UnionType):
        finds = tuple(f for f in map(_finder, info.types) if f is not None)
        return None if not finds else finds[0] if len(finds) == 1 else _in_union(finds)
    if _all_floats(info):
        return _in_floats
    if isinstance(info, mi.VarTupleType | mi.ListType) and _all_floats(info.item_type):
        return _in_float_rows
    if isinstance(info, mi.VarTupleType | mi.ListType | mi.SetType | mi.FrozenSetType):
        find = _finder(info.item_type)
        return None if find is None else _in_items(find)
    if isinstance(info, mi.TupleType):
        fixed = tuple((i, f) for i, f in enumerate(map(_finder, info.item_types)) if f is not None)
        return _in_fixed_items(fixed) if fixed else None
    if isinstance(info, mi.DictType):
        find_key, find_value = _finder(info.key_type), _finder(info.value_type)
        return None if find_key is None and find_value is None else _in_dict(find_key, find_value)
    if isinstance(info, mi.AnyType):
        return _anything
    return None  # str, int, bool, bytes, enums, literals, None: never a float


@cache
def _struct_finder(cls: type) -> Finder | None:
    """Built once a message type: only its fields that can hold an unbounded float are looked at."""
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    fields = tuple((f.name, find) for f in info.fields if (find := _finder(f.type)) is not None)
    if not fields:
        return None

    def finder(value: Any) -> tuple[str, float] | None:
        if not isinstance(value, cls):  # a member of a union that is another type
            return None
        for name, find in fields:
            found = find(getattr(value, name))
            if found is not None:
                return f".{name}{found[0]}", found[1]
        return None

    return finder


def non_finite(message: Any) -> tuple[str, float] | None:
    """Where ``message`` (a decoded Struct) holds NaN or inf at any depth: ``("poses[0][1]", inf)``."""
    find = _struct_finder(message.__class__)
    found = None if find is None else find(message)
    return None if found is None else (found[0].removeprefix("."), found[1])


def decode_checked(data: bytes, kind: Any) -> Any:
    """Decode a bus payload into ``kind`` and check what msgspec constraints cannot say: NaN and inf,
    at any depth of the message (a field, a tuple's item, a dict's value, a nested struct's field).

    Raises ``BadPayload`` naming the fault; range limits are the messages' ``msgspec.Meta``.
    """
    if len(data) > MAX_PAYLOAD:
        raise BadPayload(f"payload of {len(data)} bytes is over the {MAX_PAYLOAD}-byte limit")
    try:
        message = decoder_for(kind).decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise BadPayload(str(exc)) from None
    found = non_finite(message)
    if found is not None:
        raise BadPayload(f"{found[0]} is {found[1]!r}, not a finite number")
    return message
