"""Face finding with the Haar cascade that ships inside OpenCV (no download, fast on a Pi)."""

from __future__ import annotations

import numpy as np

from services.common.options import OptionError, at_least, whole

Box = tuple[int, int, int, int]  # x, y, width, height


class FaceDetector:
    """The largest frontal face in a grey image, or ``None``.

    ``scale_factor``, ``min_neighbors`` and ``min_face_size`` (pixels) are OpenCV's
    ``detectMultiScale`` parameters; the defaults are those of the ``fer`` package.
    """

    def __init__(self, scale_factor: float = 1.1, min_neighbors: int = 5, min_face_size: int = 50) -> None:
        import cv2

        owner = "vision (faces)"
        self.scale_factor = at_least(owner, "scale_factor", scale_factor, 1.01)
        self.min_neighbors = whole(owner, "min_neighbors", min_neighbors, low=0)
        self.min_face_size = whole(owner, "min_face_size", min_face_size, low=8)
        cascade = cv2.data.haarcascades + "haarcascade_frontalface_default.xml"  # type: ignore[attr-defined]
        self._cascade = cv2.CascadeClassifier(cascade)
        if self._cascade.empty():
            raise OptionError(f"{owner}: OpenCV's face cascade {cascade} cannot be loaded")

    def largest(self, gray: np.ndarray) -> Box | None:
        import cv2

        faces = self._cascade.detectMultiScale(
            gray,
            scaleFactor=self.scale_factor,
            minNeighbors=self.min_neighbors,
            flags=cv2.CASCADE_SCALE_IMAGE,
            minSize=(self.min_face_size, self.min_face_size),
        )
        if len(faces) == 0:
            return None
        x, y, w, h = max(faces, key=lambda box: int(box[2]) * int(box[3]))
        return int(x), int(y), int(w), int(h)
