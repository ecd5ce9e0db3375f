"""Image files as the camera (tests, demos, replaying photographs of a session)."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import msgspec
import numpy as np

from services.common.options import OptionError
from services.vision.backends.models import FrameEmotionSensor, ModelOptions

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff"}


class ImageOptions(ModelOptions, frozen=True):
    """The image files' options: the model's, and which files."""

    #: an image, or a folder of images read in name order; required
    path: str = ""
    #: start again after the last image (else no reading after it)
    loop: bool = True


class ImageFileEmotionSensor(FrameEmotionSensor):
    """Each step analyses the next image: one file, or a folder's images in name order.

    Options (``[vision.options]``): ``path`` (required), ``loop`` (start again after the last
    image, true; else ``None`` after it), and the camera's model options: ``model``, ``detector``,
    ``deepface_home``, ``light_model_path``, ``threads``, ``face_detector``, ``frames`` (images read
    per step, their emotion combined: 1) and ``frame_gap`` (s, 0.1).
    """

    owner = "vision (images)"

    Options: ClassVar[type[msgspec.Struct]] = ImageOptions

    def __init__(self, options: ImageOptions) -> None:
        path = options.path
        if not path:
            raise OptionError(f"{self.owner}: option 'path' must name an image or a folder of images")
        source = Path(path)
        if source.is_dir():
            self.images = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        elif source.is_file():
            self.images = [source]
        else:
            raise OptionError(f"{self.owner}: option 'path': {path} does not exist")
        if not self.images:
            raise OptionError(f"{self.owner}: option 'path': {path} has no images ({sorted(IMAGE_SUFFIXES)})")
        self.loop = options.loop
        self.position = 0
        super().__init__(options)

    def _warm_frame(self) -> np.ndarray | None:
        return self._read(self.images[0])

    def _frame(self) -> np.ndarray | None:
        if self.position >= len(self.images):
            if not self.loop:
                return None
            self.position = 0
        image = self.images[self.position]
        self.position += 1
        return self._read(image)

    def _read(self, image: Path) -> np.ndarray:
        import cv2

        frame = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if frame is None:
            raise OSError(f"{self.owner}: cannot read {image} as an image")
        return frame
