"""The robot's camera through OpenCV (a V4L2 device, the Pi camera through V4L2, or a pipeline)."""

from __future__ import annotations

import logging
from typing import Annotated, Any, ClassVar

import msgspec
import numpy as np

from services.common.options import Count, device_choice
from services.vision.backends.models import FrameEmotionSensor, ModelOptions

log = logging.getLogger(__name__)


class CameraOptions(ModelOptions, frozen=True):
    """The camera's options: the model's and the camera's own."""

    #: camera index (0 is /dev/video0), or a path/URL/pipeline OpenCV opens ("/dev/video0", or an
    #: image sequence "frames/%03d.png" for tests)
    device: int | str = 0
    #: frame size asked of the camera
    width: Annotated[int, msgspec.Meta(ge=32)] = 640
    height: Annotated[int, msgspec.Meta(ge=32)] = 480
    #: frames dropped before the one analysed, so it is taken now, not waiting in the driver's queue
    flush_frames: Annotated[int, msgspec.Meta(ge=0)] = 2
    #: frames read per step, their emotion combined (3 for a camera)
    frames: Count = 3


class CameraEmotionSensor(FrameEmotionSensor):
    """Facial emotion in a frame taken when asked, from ``cv2.VideoCapture``.

    Options (``[vision.options]``): ``CameraOptions``, each documented there.

    Entering loads the model and analyses one frame from the camera, so the first step is warm.
    The Pi camera on Raspberry Pi OS (libcamera) appears as a V4L2 device once the
    ``bcm2835-v4l2``/libcamera compatibility layer is on, or run the service under ``libcamerify``.
    """

    owner = "vision (camera)"

    Options: ClassVar[type[msgspec.Struct]] = CameraOptions

    def __init__(self, options: CameraOptions) -> None:
        chosen = device_choice(self.owner, "device", options.device)
        assert chosen is not None  # its type refuses None
        self.device: int | str = chosen
        self.width, self.height = options.width, options.height
        self.flush_frames = options.flush_frames
        super().__init__(options)
        self._capture: Any = None

    def _open(self) -> None:
        import cv2

        capture = cv2.VideoCapture(self.device)
        if not capture.isOpened():
            raise OSError(f"{self.owner}: cannot open camera {self.device!r} (is it connected and enabled?)")
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._capture = capture

    def _close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def _warm_frame(self) -> np.ndarray | None:
        ok, frame = self._capture.read()
        return frame if ok else None

    def _frame(self) -> np.ndarray | None:
        for _ in range(self.flush_frames):
            if not self._capture.grab():
                break
        ok, frame = self._capture.read()
        return frame if ok else None
