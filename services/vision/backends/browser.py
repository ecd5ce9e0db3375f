"""The avatar page's camera as vision's camera: each step analyses the first frame the page sends
after the request (a frame taken after the talk ended), with the same models as the robot's."""

from __future__ import annotations

import time

import numpy as np

from protocol.bus import BusSettings
from protocol.messages import Emotion
from services.common.images import decode_jpeg
from services.vision.backends.models import FrameEmotionSensor
from services.common.page_feed import PageFeed

#: how long a step waits for a frame fresher than its request before it is given none
FRAME_WAIT = 2.0


class BrowserEmotionSensor(FrameEmotionSensor):
    """Options (``[vision.options]``): the camera's ``model`` ("auto": DeepFace when its weights are
    there, else the light model), ``detector``, ``deepface_home``, ``light_model_path``, ``threads``,
    ``face_detector``, ``frames`` (1: frames read per step, their emotion combined), ``frame_gap`` (s, 0.1)
    and ``frame_wait`` (s, 2.0)."""

    owner = "vision (browser)"

    def __init__(
        self,
        bus: BusSettings | None = None,
        robot: str = "manami",
        model: str = "auto",
        detector: str = "opencv",
        deepface_home: str | None = None,
        light_model_path: str | None = None,
        threads: int = 1,
        face_detector: str = "yunet",
        frames: int = 1,
        frame_gap: float = 0.1,
        frame_wait: float = FRAME_WAIT,
    ) -> None:
        self.feed = PageFeed(bus or BusSettings(), robot, ("frame",))
        self.bus_counters = self.feed.counters  # what it dropped shows in `manami status`
        self.frame_wait = float(frame_wait)
        self._asked = 0.0
        super().__init__(model, detector, deepface_home, light_model_path, threads, face_detector, frames, frame_gap)

    def _open(self) -> None:
        self.feed.__enter__()

    def _close(self) -> None:
        self.feed.__exit__(None, None, None)

    def _warm_frame(self) -> np.ndarray | None:
        # no page yet at start: warm the model on a blank frame of the page's size instead
        return np.zeros((240, 320, 3), dtype=np.uint8)

    def _frame(self) -> np.ndarray | None:
        frame = self.feed.frame_after(self._asked, time.monotonic() + self.frame_wait)
        self._asked = time.monotonic()  # a step's next frame is one heard after this one
        return None if frame is None else decode_jpeg(frame.jpeg)

    def emotion(self, step: int, timeout: float) -> Emotion | None:
        self._asked = time.monotonic()
        return super().emotion(step, timeout)
