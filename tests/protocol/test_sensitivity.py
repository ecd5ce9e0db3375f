"""Each message type's sensitivity tag (issue 22): raw media is named once, on its types, and the
tools' gate (services.tools.common.MediaGate) follows from it."""

from __future__ import annotations

import typing

import msgspec
import pytest

from protocol.codec import decode_checked, encode
from protocol.messages import (
    RAW_MEDIA_TYPES,
    BusMessage,
    CameraFrame,
    MicAudio,
    MicLevel,
    Sensitivity,
    StepRecord,
    is_raw_media,
)
from protocol.schemas import object_schema
from services.testing import step_record
from services.tools.common import RAW_MEDIA_NAMES, MediaGate


def test_the_camera_frame_and_the_pages_sound_are_the_raw_media_types_and_a_level_is_not() -> None:
    # MicAudio is the page's sound itself (a voice); MicLevel carried an RMS number, no voice
    assert RAW_MEDIA_TYPES == {CameraFrame, MicAudio} and RAW_MEDIA_NAMES == "CameraFrame, MicAudio"
    assert MicLevel.sensitivity is Sensitivity.DERIVED
    assert {kind.sensitivity for kind in typing.get_args(BusMessage)} == set(Sensitivity)


def test_the_tag_belongs_to_the_type_never_to_the_wire() -> None:
    frame = CameraFrame(robot="r1", jpeg=b"\xff\xd8\xff", seq=3)
    assert "sensitivity" not in CameraFrame.__struct_fields__
    assert "sensitivity" not in msgspec.json.decode(msgspec.json.encode(frame))
    assert "sensitivity" not in object_schema(CameraFrame)["properties"]
    decoded = decode_checked(encode(frame), BusMessage)
    assert decoded == frame and is_raw_media(decoded)


@pytest.mark.parametrize(
    ("include_media", "passed", "summary"),
    [
        (
            False,
            ["step"],
            "manami record: left out 2 raw-media messages (CameraFrame, MicAudio); --include-media keeps them",
        ),
        (True, ["frame", "step", "frame"], None),
    ],
    ids=["default", "include-media"],
)
def test_the_gate_leaves_frames_out_unless_asked_and_counts_them(include_media, passed, summary) -> None:
    gate = MediaGate(include_media)
    messages: list[CameraFrame | StepRecord] = [
        CameraFrame(robot="r1", jpeg=b"\xff\xd8", seq=1),
        step_record(),
        CameraFrame(robot="r1", jpeg=b"\xff\xd8", seq=2),
    ]
    assert ["frame" if isinstance(m, CameraFrame) else "step" for m in messages if gate.passes(m)] == passed
    assert gate.left_out == (0 if include_media else 2)
    assert gate.summary("manami record") == summary
