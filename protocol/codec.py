"""The one codec: msgpack on the bus, JSON lines on disk; encoders and decoders built once, reused."""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import msgspec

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


def _non_finite_field(message: Any) -> str | None:
    fields: tuple[str, ...] = getattr(message, "__struct_fields__", ())
    for name in fields:
        value = getattr(message, name)
        if isinstance(value, float) and not math.isfinite(value):
            return name
    return None


def decode_checked(data: bytes, kind: Any) -> Any:
    """Decode a bus payload into ``kind`` and check what msgspec constraints cannot say (NaN, inf).

    Raises ``BadPayload`` naming the fault; range limits are the messages' ``msgspec.Meta``.
    """
    if len(data) > MAX_PAYLOAD:
        raise BadPayload(f"payload of {len(data)} bytes is over the {MAX_PAYLOAD}-byte limit")
    try:
        message = decoder_for(kind).decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise BadPayload(str(exc)) from None
    field = _non_finite_field(message)
    if field is not None:
        raise BadPayload(f"{field} is {getattr(message, field)!r}, not a finite number")
    return message
