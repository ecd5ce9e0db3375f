"""The one codec: msgpack on the bus, JSON lines on disk; encoders and decoders built once, reused."""

from __future__ import annotations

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
def decoder_for(kind: Any) -> msgspec.msgpack.Decoder:
    """The shared MessagePack decoder for ``kind`` (a Struct type or a Union of them)."""
    return msgspec.msgpack.Decoder(kind)


@cache
def _json_decoder(kind: Any) -> msgspec.json.Decoder:
    return msgspec.json.Decoder(kind)


def decode_json(data: bytes | str, kind: Any) -> Any:
    """Decode one JSON document into ``kind``; raises ``msgspec.ValidationError``/``DecodeError``."""
    return _json_decoder(kind).decode(data)
