"""Vision back-ends on real images: scikit-image's photograph of astronaut Eileen Collins (a smiling
face) and its photograph of a coffee cup (no face).

The light model is the real one (fer's quantized model through LiteRT). DeepFace's real weights
cannot be downloaded here, so the DeepFace tests run DeepFace and ONNX Runtime on a stand-in ONNX
file with the real model's layers and shapes and random weights, biased to answer "surprise":
they prove the wiring (weights check, loading, warming, detection, label mapping), not accuracy.
The stand-in is not the pinned file: the tests that load it pin its own SHA-256 in the real
one's place (``standin_pin``, given as the models' and commands' ``pin``); the others show that an
unpinned file is refused.
"""

import dataclasses

import cv2
import numpy as np
import pytest
from skimage import data

from protocol.messages import Emotion
from services.common.options import OptionError, read_options
from services.learner.scoring import emotion_score
from services.vision.backends import deepface_model
from services.vision.backends.deepface_model import DeepFaceEmotionModel, weights_path
from services.vision.backends.hardware import CameraEmotionSensor, CameraOptions
from services.vision.backends.imagefile import ImageFileEmotionSensor, ImageOptions
from services.common.model_files import ModelMissing, file_sha256
from services.vision.backends.light import LightEmotionModel
from services.vision.backends.models import choose_model, combined_emotion
from services.vision.standin import write_standin_emotion_onnx


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("photos")
    cv2.imwrite(str(folder / "1_face.png"), data.astronaut()[:, :, ::-1])
    # the same size as the face photograph, as frames of one camera are
    cv2.imwrite(str(folder / "2_no_face.png"), cv2.resize(data.coffee()[:, :, ::-1], (512, 512)))
    return folder


@pytest.fixture(scope="module")
def light_model():
    model = LightEmotionModel()
    model.load()
    return model


@pytest.fixture(scope="module")
def deepface_standin_home(tmp_path_factory):
    home = tmp_path_factory.mktemp("deepface_home")
    write_standin_emotion_onnx(weights_path(home), favourite=Emotion.SURPRISE)
    return home


@pytest.fixture(scope="module")
def standin_pin(deepface_standin_home):
    """The stand-in's own SHA-256 as the pin, given in place of the real weights' (``WEIGHTS``)."""
    return dataclasses.replace(deepface_model.WEIGHTS, sha256=file_sha256(weights_path(deepface_standin_home)))


@pytest.fixture
def isolated_deepface_env(monkeypatch, tmp_path):
    # deepface is pointed at its home through the environment; keep the test's changes to it
    monkeypatch.setenv("DEEPFACE_HOME", str(tmp_path / "default_home"))
    monkeypatch.setenv("DEEPFACE_BACKEND_ENGINE", "onnx")


def test_light_model_reads_a_smile(light_model, photos):
    frame = cv2.imread(str(photos / "1_face.png"))
    emotion = light_model.analyze(frame)
    assert emotion is Emotion.HAPPY
    assert emotion_score(emotion) == 2


def test_light_model_scores_sum_to_one_on_the_face(light_model, photos):
    frame = cv2.imread(str(photos / "1_face.png"))
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    box = light_model.detector.largest(frame)
    assert box is not None and box[2] >= 50
    emotion, scores = light_model.classify_face(light_model.face_input(gray, box))
    assert emotion is Emotion.HAPPY
    assert scores.sum() == pytest.approx(1.0, abs=0.02)
    assert scores.max() > 0.9
    probabilities = light_model.probabilities(frame)
    assert set(probabilities) == set(Emotion) - {Emotion.NO_FACE}
    assert max(probabilities, key=probabilities.get) is Emotion.HAPPY
    assert probabilities[Emotion.HAPPY] == pytest.approx(scores.max())
    assert light_model.probabilities(cv2.imread(str(photos / "2_no_face.png"))) is None


def test_no_face_gives_not_detected(light_model, photos):
    assert light_model.analyze(cv2.imread(str(photos / "2_no_face.png"))) is Emotion.NO_FACE
    assert light_model.analyze(np.zeros((120, 160, 3), dtype=np.uint8)) is Emotion.NO_FACE


def test_image_files_one_a_step_then_again(photos):
    with ImageFileEmotionSensor(ImageOptions(path=str(photos), model="light")) as sensor:
        got = [sensor.emotion(step, timeout=10.0) for step in range(3)]
    assert got == [Emotion.HAPPY, Emotion.NO_FACE, Emotion.HAPPY]


def test_image_files_without_loop_end_with_none(photos):
    with ImageFileEmotionSensor(ImageOptions(path=str(photos / "1_face.png"), model="light", loop=False)) as sensor:
        assert sensor.emotion(1, timeout=10.0) is Emotion.HAPPY
        assert sensor.emotion(2, timeout=10.0) is None


def test_camera_through_opencv_capture(photos, tmp_path):
    # OpenCV's VideoCapture opens an image sequence the way it opens a camera; frame 0 warms up
    for i, name in enumerate(["2_no_face.png", "1_face.png", "2_no_face.png", "1_face.png"]):
        (tmp_path / f"frame{i:02d}.png").write_bytes((photos / name).read_bytes())
    with CameraEmotionSensor(
        CameraOptions(device=str(tmp_path / "frame%02d.png"), flush_frames=0, model="light", frames=1)
    ) as camera:
        assert [camera.emotion(s, timeout=10.0) for s in range(3)] == [Emotion.HAPPY, Emotion.NO_FACE, Emotion.HAPPY]
        assert camera.emotion(4, timeout=10.0) is None  # the sequence is over: no frame


def test_camera_reads_three_frames_a_step_and_combines_them(photos, tmp_path):
    # frame 0 warms up; step 1 sees face, none, face; step 2 no face three times; then the sequence is over
    sequence = ["1_face.png", "1_face.png", "2_no_face.png", "1_face.png"] + ["2_no_face.png"] * 3
    for i, name in enumerate(sequence):
        (tmp_path / f"frame{i:02d}.png").write_bytes((photos / name).read_bytes())
    with CameraEmotionSensor(
        CameraOptions(device=str(tmp_path / "frame%02d.png"), flush_frames=0, model="light", frame_gap=0.0)
    ) as camera:
        assert camera.frames == 3  # the camera's default
        assert camera.emotion(1, timeout=10.0) is Emotion.HAPPY  # the frame without a face does not vote
        assert camera.emotion(2, timeout=10.0) is Emotion.NO_FACE
        assert camera.emotion(3, timeout=10.0) is None


def test_flushed_frames_are_not_analysed(photos, tmp_path):
    for i, name in enumerate(["1_face.png", "2_no_face.png", "2_no_face.png", "1_face.png"]):
        (tmp_path / f"frame{i:02d}.png").write_bytes((photos / name).read_bytes())
    with CameraEmotionSensor(
        CameraOptions(device=str(tmp_path / "frame%02d.png"), flush_frames=2, model="light", frames=1)
    ) as camera:
        assert camera.emotion(1, timeout=10.0) is Emotion.HAPPY


def test_a_camera_that_cannot_open_is_named(tmp_path):
    sensor = CameraEmotionSensor(CameraOptions(device=str(tmp_path / "no_such_camera%02d.png"), model="light"))
    with pytest.raises(OSError, match="cannot open camera"):
        sensor.__enter__()


def test_timeout_gives_none_and_the_next_step_still_works(photos):
    with ImageFileEmotionSensor(ImageOptions(path=str(photos / "1_face.png"), model="light")) as sensor:
        assert sensor.emotion(1, timeout=0.0) is None  # the analysis takes tens of ms
        assert sensor.emotion(2, timeout=10.0) is Emotion.HAPPY


def test_deepface_without_weights_says_what_to_do(isolated_deepface_env, tmp_path):
    model = DeepFaceEmotionModel(deepface_home=str(tmp_path / "empty"))
    expected = str(tmp_path / "empty" / ".deepface" / "weights" / "facial_expression_model_weights.onnx")
    with pytest.raises(ModelMissing) as error:
        model.load()
    assert expected in str(error.value)
    assert "manami vision fetch-weights" in str(error.value)
    assert 'model = "light"' in str(error.value)


def test_deepface_wiring_with_standin_weights(isolated_deepface_env, deepface_standin_home, standin_pin, photos):
    """Wiring, not accuracy: the stand-in answers "surprise" for every face it is given."""
    model = DeepFaceEmotionModel(deepface_home=str(deepface_standin_home), pin=standin_pin)
    model.load()
    assert model.analyze(cv2.imread(str(photos / "1_face.png"))) is Emotion.SURPRISE
    assert model.analyze(cv2.imread(str(photos / "2_no_face.png"))) is Emotion.NO_FACE
    probabilities = model.probabilities(cv2.imread(str(photos / "1_face.png")))
    assert set(probabilities) == set(Emotion) - {Emotion.NO_FACE}  # DeepFace's seven labels, as fractions
    assert max(probabilities, key=probabilities.get) is Emotion.SURPRISE
    assert sum(probabilities.values()) == pytest.approx(1.0)


def test_deepface_weights_that_are_not_the_pinned_file_are_refused_in_one_line(
    isolated_deepface_env, deepface_standin_home
):
    model = DeepFaceEmotionModel(deepface_home=str(deepface_standin_home))
    with pytest.raises(ModelMissing) as error:
        model.load()
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(
        f"vision: DeepFace's emotion weights (facial_expression_model_weights.onnx): "
        f"{weights_path(deepface_standin_home)} is not the pinned model (SHA-256 "
    )
    assert "expected 2131942f16003c51..." in message
    # auto does not pick a file that is not the pinned one, and says why
    model, reason = choose_model("auto", deepface_home=str(deepface_standin_home))
    assert model.name == "light" and reason.startswith("auto: vision: DeepFace's emotion weights")
    assert "is not the pinned model" in reason


def test_auto_picks_deepface_when_its_weights_are_there(isolated_deepface_env, deepface_standin_home, standin_pin):
    model, reason = choose_model("auto", deepface_home=str(deepface_standin_home), deepface_pin=standin_pin)
    assert model.name == "deepface" and model.pin is standin_pin
    assert reason == f"auto: DeepFace's weights are at {weights_path(deepface_standin_home)}"


def test_auto_falls_back_to_the_light_model_and_says_why(isolated_deepface_env, tmp_path):
    model, reason = choose_model("auto", deepface_home=str(tmp_path))
    assert model.name == "light"
    assert "weights are not at" in reason and "manami vision fetch-weights" in reason


@pytest.mark.parametrize(
    ("make", "option"),
    [
        (lambda p: ImageFileEmotionSensor(ImageOptions(path="")), "'path'"),
        (lambda p: ImageFileEmotionSensor(ImageOptions(path=str(p / "nothing"))), "does not exist"),
        (lambda p: ImageFileEmotionSensor(ImageOptions(path=str(p))), "has no images"),
        (lambda p: CameraEmotionSensor(CameraOptions(model="huge")), "'model'"),
        (lambda p: CameraEmotionSensor(CameraOptions(model="deepface", detector="mtcnn")), "'detector'"),
        (
            lambda p: CameraEmotionSensor(read_options("vision", CameraOptions, {"width": 0, "model": "light"})),
            "'width'",
        ),
        (
            lambda p: CameraEmotionSensor(read_options("vision", CameraOptions, {"frames": 0, "model": "light"})),
            "'frames'",
        ),
        (lambda p: CameraEmotionSensor(CameraOptions(model="deepface", face_detector="dlib")), "'face_detector'"),
        (
            lambda p: CameraEmotionSensor(read_options("vision", CameraOptions, {"frame_gap": -1.0, "model": "light"})),
            "'frame_gap'",
        ),
        (lambda p: LightEmotionModel(model_path=str(p / "x.tflite")), "'model_path'"),
    ],
)
def test_bad_options_are_named(tmp_path, make, option):
    with pytest.raises(OptionError, match=option):
        make(tmp_path)


def test_manami_vision_check_says_which_model_and_why(
    isolated_deepface_env, deepface_standin_home, standin_pin, tmp_path, capsys
):
    from services.cli import main
    from services.vision.command import check

    assert check(str(deepface_standin_home), pin=standin_pin) == 0
    out = capsys.readouterr().out
    assert "uses the DeepFace" in out and str(weights_path(deepface_standin_home)) in out
    assert main(["vision", "check", "--home", str(tmp_path / "empty")]) == 0
    out = capsys.readouterr().out
    assert "uses the light model" in out and "manami vision fetch-weights" in out


def test_fetch_weights_leaves_a_file_that_is_there_and_checks_it(
    isolated_deepface_env, deepface_standin_home, standin_pin, capsys
):
    from services.cli import main
    from services.vision.command import fetch_weights

    before = weights_path(deepface_standin_home).read_bytes()
    assert main(["vision", "fetch-weights", "--home", str(deepface_standin_home)]) == 1
    assert "is not the pinned model" in capsys.readouterr().err
    assert fetch_weights(str(deepface_standin_home), pin=standin_pin) == 0
    assert "is there already and is the pinned file" in capsys.readouterr().out
    assert weights_path(deepface_standin_home).read_bytes() == before


def test_fetch_weights_refuses_a_download_that_is_not_the_pinned_file(
    isolated_deepface_env, deepface_standin_home, tmp_path, capsys
):
    from services.cli import main

    source = weights_path(deepface_standin_home)
    home = tmp_path / "robot"
    assert main(["vision", "fetch-weights", "--home", str(home), "--url", source.as_uri()]) == 1
    err = capsys.readouterr().err
    found = file_sha256(source)
    assert (
        f"vision: the download failed: {source.as_uri()}: it sent a file that is not the pinned one "
        f"(SHA-256 {found[:16]}..., expected 2131942f16003c51...)\n" in err
    )
    assert "copy facial_expression_model_weights.onnx from a machine that has it" in err
    assert list(weights_path(home).parent.iterdir()) == []  # neither the file nor a part of it is left


def test_fetch_weights_tries_each_source_and_installs_the_pinned_file(
    isolated_deepface_env, deepface_standin_home, standin_pin, tmp_path, capsys
):
    from services.vision.command import fetch_weights

    source = weights_path(deepface_standin_home)
    home = tmp_path / "robot"
    missing = (tmp_path / "no_such_file.onnx").as_uri()
    assert fetch_weights(str(home), [missing, source.as_uri()], pin=standin_pin) == 0
    assert f"{weights_path(home)} is ready" in capsys.readouterr().out
    assert weights_path(home).read_bytes() == source.read_bytes()
    assert [p.name for p in weights_path(home).parent.iterdir()] == ["facial_expression_model_weights.onnx"]


def test_a_stuck_source_costs_each_step_its_timeout_and_never_more(photos):
    import threading
    import time

    unstuck = threading.Event()

    class StuckOnce(ImageFileEmotionSensor):
        """A source whose read hangs until released, as a camera that stops delivering frames."""

        images_read = 0

        def _frame(self):
            unstuck.wait(30)
            self.images_read += 1
            return super()._frame()

    with StuckOnce(ImageOptions(path=str(photos / "1_face.png"), model="light")) as sensor:
        start = time.monotonic()
        assert sensor.emotion(1, timeout=0.3) is None
        assert sensor.emotion(2, timeout=0.3) is None  # waits for the stuck read, gives up in time
        assert sensor.images_read == 0
        assert time.monotonic() - start < 1.5
        unstuck.set()
        assert sensor.emotion(3, timeout=10.0) is Emotion.HAPPY
        assert sensor.images_read == 2  # step 1's late read and step 3's: nothing was queued for step 2


H, S, N = Emotion.HAPPY, Emotion.SAD, Emotion.NEUTRAL


@pytest.mark.parametrize(
    ("readings", "expected"),
    [
        ([{H: 0.6, S: 0.4}, None, {H: 0.2, S: 0.8}], S),  # means: happy 0.4, sad 0.6; no face: no vote
        # the mean of the probabilities, not a majority of the frames: happy 0.6 against sad 0.4
        ([{H: 0.9, S: 0.1}, {H: 0.45, S: 0.55}, {H: 0.45, S: 0.55}], H),
        ([{N: 1.0}], N),
        ([None, None, None], Emotion.NO_FACE),
        ([{H: 0.5, S: 0.5}], S),  # a tie: sad comes first in Emotion
    ],
)
def test_combined_emotion_is_the_largest_mean_probability(readings, expected):
    assert combined_emotion(readings) is expected
