"""Distance from the avatar page's camera: a pinhole estimate from the width of the face.

A face ``face_width_cm`` wide (14.5 cm: an adult's typical face width as OpenCV's Haar box spans
it) that appears ``w`` pixels wide in a frame ``W`` pixels wide, taken by a camera whose horizontal
field of view is ``fov_degrees`` (60: a typical laptop webcam), is at
``d = (W / 2) / tan(fov / 2) * face_width_cm / w``. Its error is that of its two assumptions: a real
face is 13-16 cm wide (about +-10 %) and a webcam's field of view is 55-78 degrees; against the
known case of docs/browser.md ("Meet manami in your browser") it is within the ``RANGE_ERROR`` below.
No face in the frame gives no reading (the step is degraded, as an HC-SR04 with no echo).
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import msgspec

from protocol.bus import BusSettings
from services.common.options import BackendOptions, Positive
from services.common.images import HaarFaceDetector, decode_jpeg
from services.common.page_feed import PageBackend

#: the relative error the estimate is documented to, against the known case (docs/browser.md)
RANGE_ERROR = 0.15


def pinhole_distance_cm(face_pixels: float, frame_pixels: float, face_width_cm: float, fov_degrees: float) -> float:
    focal_pixels = (frame_pixels / 2) / math.tan(math.radians(fov_degrees) / 2)
    return focal_pixels * face_width_cm / face_pixels


class FaceRangeOptions(BackendOptions, frozen=True):
    """The avatar page's range's options (``[range.options]``): the pinhole estimate's assumptions."""

    #: the face's width as the Haar box spans it, cm
    face_width_cm: Positive = 14.5
    #: the camera's horizontal field of view, degrees
    fov_degrees: Positive = 60.0
    #: seconds a step waits for a frame
    frame_wait: Positive = 2.0
    #: the smallest face the cascade finds, pixels
    min_face_size: int = 30


class BrowserDistanceSensor(PageBackend):
    """Options (``[range.options]``, ``FaceRangeOptions``): face_width_cm 14.5, fov_degrees 60, frame_wait (s) 2.0,
    min_face_size (pixels) 30."""

    Options: ClassVar[type[msgspec.Struct]] = FaceRangeOptions
    provided: ClassVar[tuple[str, ...]] = ("bus", "robot")

    def __init__(self, options: FaceRangeOptions, bus: BusSettings | None = None, robot: str = "manami") -> None:
        self.face_width_cm = options.face_width_cm
        self.fov_degrees = options.fov_degrees
        self.frame_wait = options.frame_wait
        # the Haar cascade: face_width_cm is the width its box spans
        self.detector = HaarFaceDetector(min_face_size=options.min_face_size)
        super().__init__(bus, robot, ("frame",))

    def distance_cm(self, step: int, timeout: float) -> float | None:
        asked = time.monotonic()
        frame = self.feed.frame_after(asked, asked + min(timeout, self.frame_wait))
        image = None if frame is None else decode_jpeg(frame.jpeg)
        if image is None:
            return None
        box = self.detector.largest(image)
        if box is None:
            return None
        return round(pinhole_distance_cm(box[2], image.shape[1], self.face_width_cm, self.fov_degrees), 1)
