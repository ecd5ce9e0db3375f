"""DeepFace's emotion analysis (deepface 0.0.103 on ONNX Runtime), loaded and warmed once at start.

DeepFace downloads ``facial_expression_model_weights.onnx`` into ``$DEEPFACE_HOME/.deepface/weights/``
the first time it is used. A robot may be offline, and a download in the middle of a session would
stall a step, so this model never downloads: it checks the file at start and says exactly what to
do when it is missing (``manami vision fetch-weights`` on a machine that is online).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from protocol.messages import Emotion
from services.common.options import one_of
from services.common.model_files import ModelFile, ModelMissing
from services.common.images import HAAR_CASCADE

WEIGHTS_FILE = "facial_expression_model_weights.onnx"
#: DeepFace's ONNX emotion weights (5,947,004 bytes) as its v1.0 release and its Hugging Face copy
#: serve them; checked when the model loads and when ``manami vision fetch-weights`` downloads them
WEIGHTS = ModelFile(
    name=f"vision: DeepFace's emotion weights ({WEIGHTS_FILE})",
    package="",
    member=WEIGHTS_FILE,
    sha256="2131942f16003c515f6b1fb09827f9eef111048f033bcc477fbb71f0d446f2a9",
    install=f"delete it and run `manami vision fetch-weights` on a machine that is online, or copy {WEIGHTS_FILE} "
    'from one that has it; or set model = "light" in [vision.options]',
)
#: the eye cascade DeepFace's "opencv" detector loads beside the face one, from OpenCV's wheel
HAAR_EYE_CASCADE = ModelFile(
    name="vision: OpenCV's Haar eye cascade (haarcascade_eye.xml, DeepFace's opencv detector)",
    package="cv2.data",
    member="haarcascade_eye.xml",
    sha256="71cc64fc305a355dc60067880f6fbbd43dd155bd63ee3844661a1bda34b2fd8c",
    install="it ships with OpenCV: pip install 'manami[robot]' (opencv-contrib-python-headless)",
)
#: deepface detectors that need nothing beyond deepface's own dependencies ("opencv": OpenCV's
#: cascades, pinned here; the others download their weights the first time they are used)
DETECTORS = ("opencv", "retinaface", "yunet", "centerface", "skip")


def resolve_deepface_home(home: str | os.PathLike[str] | None = None) -> Path:
    """Where DeepFace keeps ``.deepface/``: ``home``, else ``$DEEPFACE_HOME``, else the user's home."""
    return Path(home) if home else Path(os.environ.get("DEEPFACE_HOME") or Path.home())


def weights_path(home: str | os.PathLike[str] | None = None) -> Path:
    return resolve_deepface_home(home) / ".deepface" / "weights" / WEIGHTS_FILE


def missing_weights_message(path: Path) -> str:
    return (
        f"vision: DeepFace's emotion weights are not at {path}. On a machine that is online run "
        f"`manami vision fetch-weights --home {path.parents[2]}` (it downloads {WEIGHTS_FILE} to that "
        f'path), or copy {WEIGHTS_FILE} to {path}; or set model = "light" in [vision.options]'
    )


def _use_deepface(home: Path) -> Any:
    # deepface reads these when it is imported and when a model is built
    os.environ["DEEPFACE_HOME"] = str(home)
    os.environ.setdefault("DEEPFACE_BACKEND_ENGINE", "onnx")
    try:
        from deepface import DeepFace
    except ImportError as exc:
        raise ModelMissing(
            f"vision: deepface cannot be imported ({exc}); install the robot extra: pip install 'manami[robot]'"
        ) from None
    return DeepFace


class DeepFaceEmotionModel:
    """Emotion of the largest face in a frame, from ``DeepFace.analyze``.

    Options: ``detector`` (DeepFace's face detector: "opencv", the default and the fastest on a Pi;
    also "retinaface", "yunet", "centerface", "skip"), ``deepface_home`` (default ``$DEEPFACE_HOME``
    or the user's home). ``pin``: the weights' pinned digest (``WEIGHTS``; a check with stand-in
    weights pins their own).
    """

    name = "deepface"

    def __init__(self, detector: str = "opencv", deepface_home: str | None = None, pin: ModelFile = WEIGHTS) -> None:
        self.detector = one_of("vision (deepface)", "detector", detector, DETECTORS)
        self.pin = pin
        self.home = resolve_deepface_home(deepface_home)
        self.weights = weights_path(self.home)
        self._deepface: Any = None

    def describe(self) -> str:
        return f"DeepFace (emotion model {self.weights}, {self.pin.describe()}, detector {self.detector}, ONNX Runtime)"

    def check_weights(self) -> None:
        if not self.weights.is_file():
            raise ModelMissing(missing_weights_message(self.weights))
        self.pin.verified(self.weights)

    def load(self) -> None:
        """Check the weights, build the model and run one whole analysis, so no step pays for it."""
        self.check_weights()
        if self.detector == "opencv":
            # DeepFace reads them from cv2/data (and downloads them when they are not there)
            HAAR_CASCADE.verified()
            HAAR_EYE_CASCADE.verified()
        deepface = _use_deepface(self.home)
        try:
            deepface.build_model(task="facial_attribute", model_name="Emotion")
            deepface.build_model(task="face_detector", model_name=self.detector)
        except ValueError as exc:
            raise ModelMissing(f"vision: DeepFace cannot load {self.weights}: {exc}") from None
        self._deepface = deepface
        warm = np.full((240, 320, 3), 128, dtype=np.uint8)
        deepface.analyze(
            warm, actions=("emotion",), detector_backend=self.detector, enforce_detection=False, silent=True
        )

    def _largest_face(self, frame_bgr: np.ndarray) -> dict[str, Any] | None:
        if self._deepface is None:
            raise RuntimeError("vision: the DeepFace model is not loaded")
        from deepface.modules.exceptions import FaceNotDetected

        try:
            faces = self._deepface.analyze(
                frame_bgr, actions=("emotion",), detector_backend=self.detector, enforce_detection=True, silent=True
            )
        except FaceNotDetected:
            return None
        largest: dict[str, Any] = max(faces, key=lambda face: face["region"]["w"] * face["region"]["h"])
        return largest

    def analyze(self, frame_bgr: np.ndarray) -> Emotion:
        face = self._largest_face(frame_bgr)
        return Emotion.NO_FACE if face is None else Emotion(face["dominant_emotion"])

    def probabilities(self, frame_bgr: np.ndarray) -> dict[Emotion, float] | None:
        """DeepFace's probability of each emotion (it gives percentages) for the largest face; ``None``: no face."""
        face = self._largest_face(frame_bgr)
        if face is None:
            return None
        return {Emotion(label): float(percent) / 100.0 for label, percent in face["emotion"].items()}
