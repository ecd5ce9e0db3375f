"""PyAudio set-up shared by the microphone (audio) and the speaker (voice)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any


class AudioDeviceError(OSError):
    """No sound device matches what the config asks for; the message lists the ones there are."""


@contextlib.contextmanager
def _native_stderr_silenced() -> Iterator[None]:
    # PortAudio probes ALSA, JACK and OSS at start and prints a screenful for each one that is
    # absent; the real errors come later, from opening the stream, and are not hidden.
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def open_pyaudio() -> Any:
    """A ``pyaudio.PyAudio`` instance, without PortAudio's start-up noise on stderr."""
    try:
        import pyaudio
    except ImportError as exc:
        raise AudioDeviceError(
            f"PyAudio is not installed ({exc}); install the robot extra: pip install 'manami[robot]' "
            "(it builds against portaudio19-dev)"
        ) from None
    with _native_stderr_silenced():
        return pyaudio.PyAudio()


def find_device(pa: Any, device: int | str | None, *, direction: str) -> int | None:
    """The PortAudio index of ``device`` (an index, or a name or part of one) for input or output.

    ``None`` means the system default; it is checked to exist so the error comes at start.
    """
    key = "maxInputChannels" if direction == "input" else "maxOutputChannels"
    devices = [pa.get_device_info_by_index(i) for i in range(pa.get_device_count())]
    usable = [d for d in devices if d.get(key, 0) > 0]
    names = ", ".join(f"{d['index']}: {d['name']}" for d in usable) or "none"
    if device is None:
        if not usable:
            raise AudioDeviceError(f"no sound {direction} device found (devices: {names})")
        return None
    if isinstance(device, int):
        if any(d["index"] == device for d in usable):
            return device
        raise AudioDeviceError(f"sound {direction} device {device} does not exist (devices: {names})")
    exact = [d for d in usable if d["name"] == device]
    partial = exact or [d for d in usable if device.lower() in str(d["name"]).lower()]
    if not partial:
        raise AudioDeviceError(f"no sound {direction} device named {device!r} (devices: {names})")
    return int(partial[0]["index"])
