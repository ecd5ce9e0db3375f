"""The fake camera and microphone Chromium is given in the browser tests and the benchmark: a y4m
video of a real photograph (scikit-image's astronaut) and a WAV of a real labelled conversation
(pyannote.audio's sample) followed by silence. A test double shipped in the package, like
gpiozero's mock pins; it needs the dev extra (scikit-image and the speech sample)."""

from __future__ import annotations

import wave
from pathlib import Path
from typing import Any

import numpy as np

#: the camera's frame (a webcam's VGA) and where the photograph sits in it
WIDTH, HEIGHT = 640, 480
SAMPLE_RATE = 16000
#: the microphone's WAV: pyannote.audio's labelled telephone conversation (services/audio/speech_sample.py)
#: from 3 s to 18 s of it, 3.69 s of the line's hiss and then 11.2 s of two people talking, and
#: silence after it to the end (Chromium plays the file once, from when the page opens the microphone)
CONVERSATION = (3.0, 18.0)
TAIL_SILENCE = 90.0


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


def conversation_wav(path: Path) -> list[tuple[float, float]]:
    """Write the test's microphone WAV; returns its labelled speech turns, (start, end) in seconds of it."""
    from services.audio import speech_sample
    from services.audio.backends.wavfile import read_wav_mono

    samples, rate = read_wav_mono(speech_sample.SAMPLE_WAV.verified())
    assert rate == SAMPLE_RATE, rate
    first, last = CONVERSATION
    part = samples[int(first * rate) : int(last * rate)]
    with wave.open(str(path), "wb") as target:
        target.setnchannels(1)
        target.setsampwidth(2)
        target.setframerate(SAMPLE_RATE)
        target.writeframes(np.concatenate([part, np.zeros(int(TAIL_SILENCE * rate), np.int16)]).tobytes())
    return [
        (max(start, first) - first, min(end, last) - first)
        for start, end in speech_sample.speech_turns()
        if start < last and end > first
    ]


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
