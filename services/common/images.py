"""Camera images as vision and range (their browser back-ends) both use them: a JPEG of the avatar
page decoded, and the largest face in a frame from OpenCV's Haar cascade (vision's other face finder,
YuNet, is services/vision/faces.py)."""

from __future__ import annotations

import numpy as np

from services.common.model_files import ModelFile
from services.common.options import OptionError, at_least, whole

Box = tuple[int, int, int, int]  # x, y, width, height

#: OpenCV's frontal face cascade, as opencv(-contrib)-python(-headless) wheels ship it in cv2/data
HAAR_CASCADE = ModelFile(
    name="vision: OpenCV's Haar face cascade (haarcascade_frontalface_default.xml)",
    package="cv2.data",
    member="haarcascade_frontalface_default.xml",
    sha256="0f7d4527844eb514d4a4948e822da90fbb16a34a0bbbbc6adc6498747a5aafb0",
    install="it ships with OpenCV: pip install 'manami[robot]' (opencv-contrib-python-headless)",
)


def decode_jpeg(jpeg: bytes) -> np.ndarray | None:
    """A JPEG's BGR pixels, or ``None`` when it is not one OpenCV can read."""
    import cv2

    frame = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
    return frame if frame is not None and frame.size else None


def grey(frame: np.ndarray) -> np.ndarray:
    """A BGR frame in grey (a grey one as it is)."""
    import cv2

    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


class HaarFaceDetector:
    """The largest frontal face in a frame (grey or BGR), or ``None``, from OpenCV's Haar cascade.

    ``scale_factor``, ``min_neighbors`` and ``min_face_size`` (pixels) are OpenCV's
    ``detectMultiScale`` parameters; the defaults are those of the ``fer`` package.
    """

    name = "haar"

    def __init__(self, scale_factor: float = 1.1, min_neighbors: int = 5, min_face_size: int = 50) -> None:
        import cv2

        owner = "vision (faces)"
        self.scale_factor = at_least(owner, "scale_factor", scale_factor, 1.01)
        self.min_neighbors = whole(owner, "min_neighbors", min_neighbors, low=0)
        self.min_face_size = whole(owner, "min_face_size", min_face_size, low=8)
        cascade = HAAR_CASCADE.verified()
        self._cascade = cv2.CascadeClassifier(str(cascade))
        if self._cascade.empty():
            raise OptionError(f"{owner}: OpenCV's face cascade {cascade} cannot be loaded")

    def describe(self) -> str:
        return f"Haar cascade, {HAAR_CASCADE.describe()}"

    def largest(self, frame: np.ndarray) -> Box | None:
        import cv2

        faces = self._cascade.detectMultiScale(
            grey(frame),
            scaleFactor=self.scale_factor,
            minNeighbors=self.min_neighbors,
            flags=cv2.CASCADE_SCALE_IMAGE,
            minSize=(self.min_face_size, self.min_face_size),
        )
        if len(faces) == 0:
            return None
        x, y, w, h = max(faces, key=lambda box: int(box[2]) * int(box[3]))
        return int(x), int(y), int(w), int(h)
