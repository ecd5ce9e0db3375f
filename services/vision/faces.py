"""Face finding: OpenCV's YuNet (the default) or its Haar cascade (the fallback), each model pinned.

YuNet (``cv2.FaceDetectorYN``, the 2023mar model of the OpenCV model zoo, MIT licence, 232 kB) is
package data (``services/vision/models/``, with its licence beside it); it finds faces that fill the
frame, faces ~1/10 of it wide (a child at 2 m), faces tilted 30 degrees, in dim, noisy and
JPEG-compressed frames and from a 320 x 240 camera, where the cascade misses one of the two faces
filling the frame, all four tilted ones and one of two at 2 m from the small camera
(tests/vision/test_faces.py). It
runs on the frame scaled down to ``detect_width`` pixels: 4-6 ms a frame on the 2-core development
VM (``python -m bench.vision_faces``), and a face that fills a 640 x 480 frame falls within the
10-300 px faces it was trained on.

The Haar cascade (services/common/images.py) is the file that ships inside OpenCV (``cv2/data``), pinned by its hash too.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from services.common.images import Box, HaarFaceDetector
from services.common.model_files import ModelFile
from services.common.options import between, one_of, whole

#: the model zoo's face_detection_yunet_2023mar.onnx (opencv/opencv_zoo, models/face_detection_yunet/,
#: MIT, Shiqi Yu): its SHA-256 is the one the zoo's Git LFS pointer for it records
YUNET_MODEL = ModelFile(
    name="vision: the YuNet face detector (face_detection_yunet_2023mar.onnx)",
    package="services.vision",
    member="models/face_detection_yunet_2023mar.onnx",
    sha256="8f2383e4dd3cfbb4553ea8718107fc0423210dc964f9f4280604804ed2552fa4",
    install="it is package data of manami (services/vision/models/): reinstall manami, "
    'or set face_detector = "haar" in [vision.options]',
)

FACE_DETECTORS = ("yunet", "haar")


class FaceFinder(Protocol):
    name: str

    def describe(self) -> str: ...

    def largest(self, frame: np.ndarray) -> Box | None: ...


class YuNetFaceDetector:
    """The largest face in a frame (BGR or grey), or ``None``, from YuNet.

    ``score_threshold`` (0.6: faces in the tests score 0.89-0.96 and nothing on the photographs
    without one scores over 0.33), ``nms_threshold`` (0.3, the zoo's), ``detect_width`` (320: a wider
    frame is scaled down to it for finding; the box is given in the frame's own pixels).
    """

    name = "yunet"

    def __init__(self, score_threshold: float = 0.6, nms_threshold: float = 0.3, detect_width: int = 320) -> None:
        import cv2

        owner = "vision (faces)"
        self.score_threshold = between(owner, "score_threshold", score_threshold, 0.0, 1.0)
        self.nms_threshold = between(owner, "nms_threshold", nms_threshold, 0.0, 1.0)
        self.detect_width = whole(owner, "detect_width", detect_width, low=32)
        self.model = YUNET_MODEL.verified()
        # OpenCV 5 warns at each create that its new graph engine ignores targets: nothing to act on
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        try:
            # the input size is set per frame (setInputSize); top_k: candidates kept before NMS
            square = (self.detect_width, self.detect_width)
            self._net = cv2.FaceDetectorYN.create(
                str(self.model), "", square, self.score_threshold, self.nms_threshold, 50
            )
        finally:
            cv2.utils.logging.setLogLevel(level)
        self._input_size = (0, 0)

    def describe(self) -> str:
        return f"YuNet at {self.detect_width} px wide, score >= {self.score_threshold}, {YUNET_MODEL.describe()}"

    def largest(self, frame: np.ndarray) -> Box | None:
        import cv2

        height, width = frame.shape[:2]
        image = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2 else frame
        scale = min(1.0, self.detect_width / width)
        if scale < 1.0:
            image = cv2.resize(image, (round(width * scale), round(height * scale)), interpolation=cv2.INTER_AREA)
        size = (image.shape[1], image.shape[0])
        if size != self._input_size:
            self._net.setInputSize(size)
            self._input_size = size
        _, faces = self._net.detect(image)
        if faces is None or len(faces) == 0:
            return None
        x, y, w, h = (float(v) / scale for v in max(faces, key=lambda face: float(face[2]) * float(face[3]))[:4])
        # a face filling the frame is boxed past its edges: the box is cut to the frame
        x1, y1 = max(0, round(x)), max(0, round(y))
        x2, y2 = min(width, round(x + w)), min(height, round(y + h))
        if x2 - x1 < 1 or y2 - y1 < 1:
            return None
        return x1, y1, x2 - x1, y2 - y1


def face_detector(
    name: str = "yunet",
    *,
    scale_factor: float = 1.1,
    min_neighbors: int = 5,
    min_face_size: int = 50,
    score_threshold: float = 0.6,
    detect_width: int = 320,
) -> FaceFinder:
    """The face detector ``name`` ("yunet" or "haar") with its options; the others are not used."""
    one_of("vision", "face_detector", name, FACE_DETECTORS)
    if name == "haar":
        return HaarFaceDetector(scale_factor, min_neighbors, min_face_size)
    return YuNetFaceDetector(score_threshold, detect_width=detect_width)
