"""The avatar page's camera as vision's camera: each step analyses the first frame the page sends
after the request (a frame taken after the talk ended), with the same models as the robot's."""

from __future__ import annotations

import time
from typing import ClassVar

import msgspec
import numpy as np

from protocol.bus import BusSettings
from protocol.messages import Emotion
from services.common.images import decode_jpeg
from services.common.options import NotNegative
from services.vision.backends.models import FrameEmotionSensor, ModelOptions
from services.common.page_feed import PageFeed

#: how long a step waits for a frame fresher than its request before it is given none
FRAME_WAIT = 2.0


class BrowserFrameOptions(ModelOptions, frozen=True):
    """The avatar page's camera's options: the model's, and how long a step waits for a frame."""

    #: seconds a step waits for a frame fresher than its request
    frame_wait: NotNegative = FRAME_WAIT


class BrowserEmotionSensor(FrameEmotionSensor):
    """Options (``[vision.options]``): the camera's ``model`` ("auto": DeepFace when its weights are
    there, else the light model), ``detector``, ``deepface_home``, ``light_model_path``, ``threads``,
    ``face_detector``, ``frames`` (1: frames read per step, their emotion combined), ``frame_gap`` (s, 0.1)
    and ``frame_wait`` (s, 2.0)."""

    owner = "vision (browser)"

    Options: ClassVar[type[msgspec.Struct]] = BrowserFrameOptions
    provided: ClassVar[tuple[str, ...]] = ("bus", "robot")

    def __init__(
        self,
        options: BrowserFrameOptions,
        bus: BusSettings | None = None,
        robot: str = "manami",
    ) -> None:
        self.feed = PageFeed(bus or BusSettings(), robot, ("frame",))
        self.bus_counters = self.feed.counters  # what it dropped shows in `manami status`
        self.frame_wait = options.frame_wait
        self._asked = 0.0
        super().__init__(options)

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
