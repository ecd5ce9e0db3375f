"""The contract every manami process shares: message types, the codec, the action catalogue,
the key expressions (``protocol.keys``) and thin Zenoh helpers (``protocol.bus``, imported on use).
"""

from protocol.catalogue import Action, Catalogue, CatalogueError, load_catalogue, default_catalogue_path
from protocol.codec import decode_json, encode, encode_json, decoder_for
from protocol.messages import EMOTIONS, Emotion, StepRecord

__all__ = [
    "Action",
    "Catalogue",
    "CatalogueError",
    "EMOTIONS",
    "Emotion",
    "StepRecord",
    "decode_json",
    "decoder_for",
    "default_catalogue_path",
    "encode",
    "encode_json",
    "load_catalogue",
]
