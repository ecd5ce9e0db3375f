"""Model files pinned by hash: the digest is checked, and a missing or altered file is one line naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.common.model_files import ModelFile, ModelMissing, file_sha256
from services.vision.backends.deepface_model import HAAR_EYE_CASCADE
from services.vision.backends.light import FER_MODEL
from services.common.images import HAAR_CASCADE
from services.vision.faces import YUNET_MODEL

#: SHA-256 of b"abc" (FIPS 180-2, appendix B.1)
ABC = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def model(sha256: str = ABC, **fields: object) -> ModelFile:
    return ModelFile(
        **{"name": "test: a model", "package": "protocol", "member": "abc.bin", "sha256": sha256, "install": "copy it"}
        | fields  # type: ignore[arg-type]
    )


def test_the_digest_is_sha256_of_the_whole_file_read_in_chunks(tmp_path: Path) -> None:
    path = tmp_path / "abc.bin"
    path.write_bytes(b"abc")
    assert file_sha256(path) == ABC
    path.write_bytes(b"a" * 1_000_000)  # FIPS 180-2 appendix B.3, over a chunk boundary with the next line
    assert file_sha256(path) == "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"


def test_a_file_with_the_pinned_digest_is_given_back(tmp_path: Path) -> None:
    path = tmp_path / "abc.bin"
    path.write_bytes(b"abc")
    assert model().verified(path) == path


def test_an_altered_file_is_refused_naming_the_model_the_path_and_both_digests(tmp_path: Path) -> None:
    path = tmp_path / "abc.bin"
    path.write_bytes(b"abd")
    with pytest.raises(ModelMissing) as error:
        model().verified(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"test: a model: {path} is not the pinned model (SHA-256 ")
    assert f"expected {ABC[:16]}...); copy it" in message


@pytest.mark.parametrize(
    "fields, expected",
    [
        (
            {"package": "no_such_package_here"},
            "test: a model: the model file is missing (no_such_package_here is not installed); copy it",
        ),
        (
            {"package": "no-such-dist", "distribution": True},
            "test: a model: the model file is missing (no-such-dist is not installed); copy it",
        ),
    ],
)
def test_a_model_whose_package_is_not_installed_says_so(fields: dict[str, object], expected: str) -> None:
    with pytest.raises(ModelMissing, match=None) as error:
        model(**fields).verified()
    assert str(error.value) == expected


def test_a_missing_member_of_an_installed_package_names_where_it_was_looked_for() -> None:
    with pytest.raises(ModelMissing) as error:
        model().verified()
    assert "the model file is missing at " in str(error.value) and str(error.value).endswith("abc.bin; copy it")


@pytest.mark.parametrize(
    "pinned, name, size, description",
    [
        (
            FER_MODEL,
            "emotion_model_quantized.tflite",
            (50_000, 200_000),
            "vision: the light model (fer's emotion_model_quantized.tflite) (sha256 65e3961bb68f)",
        ),
        (  # manami's own package data
            YUNET_MODEL,
            "face_detection_yunet_2023mar.onnx",
            (232_589, 232_589),
            "vision: the YuNet face detector (face_detection_yunet_2023mar.onnx) (sha256 8f2383e4dd3c)",
        ),
        (  # in OpenCV's wheel
            HAAR_CASCADE,
            "haarcascade_frontalface_default.xml",
            (900_000, 1_000_000),
            "vision: OpenCV's Haar face cascade (haarcascade_frontalface_default.xml) (sha256 0f7d4527844e)",
        ),
        (
            HAAR_EYE_CASCADE,
            "haarcascade_eye.xml",
            (300_000, 400_000),
            "vision: OpenCV's Haar eye cascade (haarcascade_eye.xml, DeepFace's opencv detector) (sha256 71cc64fc305a)",
        ),
    ],
    ids=["fer", "yunet", "haar", "haar-eye"],
)
def test_each_installed_model_file_is_the_pinned_one(
    pinned: ModelFile, name: str, size: tuple[int, int], description: str
) -> None:
    path = pinned.verified()
    assert path.name == name and size[0] <= path.stat().st_size <= size[1]
    assert pinned.describe() == description


def test_a_model_with_no_place_in_a_package_is_checked_at_the_path_given(tmp_path: Path) -> None:
    elsewhere = model(package="")
    with pytest.raises(ModelMissing) as error:
        elsewhere.verified()
    assert str(error.value) == "test: a model: the model file is missing (no path was given); copy it"
    path = tmp_path / "abc.bin"
    path.write_bytes(b"abc")
    assert elsewhere.path() is None and elsewhere.verified(path) == path
