"""The fake camera and microphone Chromium is given in the browser tests and the benchmark: a y4m
video of a real photograph (scikit-image's astronaut); the microphone's WAV, a real labelled
conversation, is services/audio/speech_sample.py's ``conversation_wav``. A test double shipped in
the package, like gpiozero's mock pins; it needs the dev extra (scikit-image)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: the camera's frame (a webcam's VGA) and where the photograph sits in it
WIDTH, HEIGHT = 640, 480


def astronaut_frame() -> np.ndarray:
    """The astronaut (512 x 512) scaled to 480 x 480 in the middle of a grey 640 x 480 frame (RGB)."""
    import cv2
    from skimage import data

    photo = cv2.resize(data.astronaut(), (HEIGHT, HEIGHT), interpolation=cv2.INTER_AREA)  # type: ignore[no-untyped-call]
    frame = np.full((HEIGHT, WIDTH, 3), 128, dtype=np.uint8)
    left = (WIDTH - HEIGHT) // 2
    frame[:, left : left + HEIGHT] = photo
    return frame


def write_y4m(path: Path, rgb: np.ndarray, frames: int = 1, fps: int = 5) -> Path:
    """YUV4MPEG2 with 4:2:0 chroma (BT.601 full range, as JPEG); Chromium loops its frames."""
    height, width, _ = rgb.shape
    r, g, b = (rgb[..., i].astype(np.float64) for i in range(3))
    y = 0.299 * r + 0.587 * g + 0.114 * b
    u = -0.168736 * r - 0.331264 * g + 0.5 * b + 128
    v = 0.5 * r - 0.418688 * g - 0.081312 * b + 128

    def half(plane: np.ndarray) -> np.ndarray:
        halved: np.ndarray = plane.reshape(height // 2, 2, width // 2, 2).mean(axis=(1, 3))
        return halved

    planes = b"".join(np.clip(np.rint(p), 0, 255).astype(np.uint8).tobytes() for p in (y, half(u), half(v)))
    with path.open("wb") as handle:
        handle.write(f"YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C420jpeg\n".encode())
        for _ in range(frames):
            handle.write(b"FRAME\n" + planes)
    return path


CHROMIUM = "/usr/bin/chromium"  # Debian's package; Playwright never downloads a browser here
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def chromium_with_fake_media(playwright: Any, profile: Path, video: Path, audio: Path) -> Any:
    """A persistent Chromium context on a fresh profile folder whose camera plays ``video`` (y4m,
    looped) and whose microphone plays ``audio`` (WAV) once, from when a page opens it."""
    if not Path(CHROMIUM).exists():
        raise RuntimeError(f"{CHROMIUM} is missing: it is a Debian package of the project (deploy/apt-packages.txt)")
    return playwright.chromium.launch_persistent_context(
        str(profile),
        executable_path=CHROMIUM,
        headless=True,
        args=[
            *CHROMIUM_FLAGS,
            "--use-fake-ui-for-media-stream",
            "--use-fake-device-for-media-stream",
            "--autoplay-policy=no-user-gesture-required",
            f"--use-file-for-fake-video-capture={video}",
            f"--use-file-for-fake-audio-capture={audio}%noloop",
        ],
    )
