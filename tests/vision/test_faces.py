"""Faces found where a robot's camera sees them, on real photographs (no process).

The photographs are ones public packages redistribute (services/vision/camera_conditions.py says
where each comes from): scikit-image's astronaut.png (NASA, Eileen Collins, public domain) and
matplotlib's grace_hopper.jpg (U.S. Navy portrait, public domain) with a face; scikit-image's
coffee (CC0), rocket (SpaceX, public domain), chelsea (CC0), brick (CC0) and coins (Brooklyn
Museum, no known copyright restrictions) without one. Each condition (near, far, tilted +-30
degrees, dim, noisy, JPEG quality 30, 320 x 240, far at 320 x 240) is made in the test from the
portrait. A face counts as found when the largest box holds the face's centre.

Found / total (YuNet, the default; Haar, the fallback): faces 18/18 and 12/18 (Haar misses both
portraits tilted either way, the astronaut far at 320 x 240 and Grace Hopper near); made-up faces on
the five photographs without one 0/5 and 1/5 (Haar finds a face among the coins, and the light
model reads it as happy: a +2 reward for nobody).
"""

from __future__ import annotations

import numpy as np
import pytest

from protocol.messages import Emotion
from services.common.model_files import ModelMissing
from services.common.options import OptionError
from services.vision.backends.light import LightEmotionModel
from services.vision.camera_conditions import CONDITIONS, FACELESS, PORTRAIT_FACES, box_holds, camera_frames
from services.common.images import HAAR_CASCADE, HaarFaceDetector
from services.vision.faces import YUNET_MODEL, YuNetFaceDetector, face_detector

#: what the Haar fallback misses (measured; the reason YuNet is the default)
HAAR_MISSES = {
    ("astronaut", "tilt+30"),
    ("astronaut", "tilt-30"),
    ("astronaut", "far 320x240"),
    ("grace_hopper", "near"),
    ("grace_hopper", "tilt+30"),
    ("grace_hopper", "tilt-30"),
}
HAAR_MADE_UP = {"coins"}


@pytest.fixture(scope="module")
def frames():
    return {(frame.photo, frame.condition): frame for frame in camera_frames()}


@pytest.fixture(scope="module")
def detectors():
    return {"yunet": YuNetFaceDetector(), "haar": HaarFaceDetector()}


@pytest.mark.parametrize("condition", CONDITIONS)
@pytest.mark.parametrize("photo", sorted(PORTRAIT_FACES))
def test_yunet_finds_the_face_in_every_camera_condition(frames, detectors, photo, condition):
    frame = frames[photo, condition]
    box = detectors["yunet"].largest(frame.image)
    assert box_holds(box, frame.face_centre), (box, frame.face_centre)
    height, width = frame.image.shape[:2]
    x, y, w, h = box
    assert 0 <= x and 0 <= y and x + w <= width and y + h <= height  # cut to the frame


def test_the_haar_fallback_misses_the_near_the_tilted_and_the_small_faces(frames, detectors):
    faces = {key: frame for key, frame in frames.items() if frame.face_centre is not None}
    missed = {key for key, f in faces.items() if not box_holds(detectors["haar"].largest(f.image), f.face_centre)}
    assert missed == HAAR_MISSES
    assert len(faces) - len(missed) == 12


@pytest.mark.parametrize("photo", FACELESS)
@pytest.mark.parametrize("detector", ["yunet", "haar"])
def test_no_face_is_made_up_on_photographs_without_one(frames, detectors, detector, photo):
    box = detectors[detector].largest(frames[photo, "no face"].image)
    if detector == "haar" and photo in HAAR_MADE_UP:
        assert box is not None  # the fallback's known false face
    else:
        assert box is None, box


@pytest.mark.parametrize("shape", [(240, 320), (240, 320, 3), (480, 640, 3)])
def test_yunet_takes_grey_and_colour_frames_and_a_blank_one_has_no_face(detectors, shape):
    assert detectors["yunet"].largest(np.zeros(shape, dtype=np.uint8)) is None
    assert detectors["yunet"].largest(np.full(shape, 255, dtype=np.uint8)) is None


def test_a_grey_portrait_is_found_as_the_colour_one(frames, detectors):
    import cv2

    frame = frames["astronaut", "320x240"]
    grey = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
    assert box_holds(detectors["yunet"].largest(grey), frame.face_centre)
    assert box_holds(detectors["haar"].largest(grey), frame.face_centre)


def test_the_light_model_reads_the_smile_where_yunet_finds_it(frames):
    model = LightEmotionModel()  # YuNet by default
    model.load()
    read = [model.analyze(frames["astronaut", condition].image) for condition in CONDITIONS]
    assert read == [Emotion.HAPPY] * len(CONDITIONS)
    assert model.analyze(frames["coins", "no face"].image) is Emotion.NO_FACE


@pytest.mark.parametrize(
    ("make", "option"),
    [
        (lambda: face_detector("mtcnn"), "'face_detector'"),
        (lambda: YuNetFaceDetector(score_threshold=1.5), "'score_threshold'"),
        (lambda: YuNetFaceDetector(detect_width=8), "'detect_width'"),
        (lambda: LightEmotionModel(face_detector="dlib"), "'face_detector'"),
    ],
)
def test_bad_detector_options_are_named(make, option):
    with pytest.raises(OptionError, match=option):
        make()


@pytest.mark.parametrize("model", [YUNET_MODEL, HAAR_CASCADE], ids=["yunet", "haar"])
def test_an_altered_detector_model_is_one_line_naming_it(tmp_path, model):
    altered = tmp_path / model.member.rsplit("/", 1)[-1]
    data = bytearray(model.verified().read_bytes())
    data[len(data) // 2] ^= 1  # one bit
    altered.write_bytes(bytes(data))
    with pytest.raises(ModelMissing) as error:
        model.verified(altered)
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"{model.name}: {altered} is not the pinned model")
