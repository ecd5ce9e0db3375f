"""The robot's speaker through PyAudio (a USB speaker on the Raspberry Pi)."""

from __future__ import annotations

import logging
import wave
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar

import msgspec

from protocol.catalogue import Action
from services.common.audio_devices import find_device, open_pyaudio
from services.common.options import BackendOptions, OptionError, Positive, device_choice, one_of
from protocol.catalogue import voice_file

log = logging.getLogger(__name__)


class VoiceFileMissing(FileNotFoundError):
    """An action's voice file is not there; the message says how to make it."""


class SpeakerOptions(BackendOptions, frozen=True):
    """The speaker's options (``[voice.options]``)."""

    #: folder of the voice files (``manami voices`` makes them)
    voices_dir: str = "voices"
    #: PortAudio device index or (part of) its name; None: the system default
    device: int | str | None = None
    #: what a missing file does: "skip" (log and stay silent) or "error"
    missing: str = "skip"
    #: audio written per call, seconds
    chunk_seconds: Positive = 0.1


class PyAudioSpeaker:
    """Plays ``<voices_dir>/<action id>.wav`` for each action, blocking until it has been played.

    Options (``[voice.options]``): ``SpeakerOptions``, each documented there.
    """

    Options: ClassVar[type[msgspec.Struct]] = SpeakerOptions

    def __init__(self, options: SpeakerOptions) -> None:
        owner = "voice (pyaudio)"
        if not options.voices_dir:
            raise OptionError(f"{owner}: option 'voices_dir' must name a folder, not {options.voices_dir!r}")
        self.voices_dir = Path(options.voices_dir)
        self.device = device_choice(owner, "device", options.device)
        self.missing = one_of(owner, "missing", options.missing, {"skip", "error"})
        self.chunk_seconds = options.chunk_seconds
        self._pa: Any = None
        self._index: int | None = None
        self._stream: Any = None
        self._stream_format: tuple[int, int, int] | None = None

    def __enter__(self) -> PyAudioSpeaker:
        self._pa = open_pyaudio()
        try:
            self._index = find_device(self._pa, self.device, direction="output")
        except BaseException:
            self._pa.terminate()
            self._pa = None
            raise
        if not self.voices_dir.is_dir():
            log.warning("voice: %s does not exist; run `manami voices --out %s`", self.voices_dir, self.voices_dir)
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self._close_stream()
        if self._pa is not None:
            self._pa.terminate()
            self._pa = None

    def say(self, action: Action) -> None:
        if self._pa is None:
            raise RuntimeError("voice: the speaker is not open (use the back-end as a context manager)")
        path = voice_file(self.voices_dir, action)
        if not path.is_file():
            message = f"voice: {path} is missing; run `manami voices --out {self.voices_dir}` to make it"
            if self.missing == "error":
                raise VoiceFileMissing(message)
            log.warning(message)
            return
        self.play(path)

    def play(self, path: Path) -> None:
        try:
            wav = wave.open(str(path), "rb")
        except (OSError, EOFError, wave.Error) as exc:
            raise VoiceFileMissing(f"voice: cannot read {path} as a WAV file: {exc}") from None
        with wav:
            stream = self._output(wav.getsampwidth(), wav.getnchannels(), wav.getframerate())
            if stream.is_stopped():
                stream.start_stream()
            try:
                chunk = max(1, int(wav.getframerate() * self.chunk_seconds))
                while data := wav.readframes(chunk):
                    stream.write(data)
            finally:
                stream.stop_stream()  # waits until the last buffer has been played

    def _output(self, width: int, channels: int, rate: int) -> Any:
        # one stream while the voice files share a format: no open and close (and no click) per line
        if self._stream is not None and self._stream_format == (width, channels, rate):
            return self._stream
        self._close_stream()
        self._stream = self._pa.open(
            format=self._pa.get_format_from_width(width),
            channels=channels,
            rate=rate,
            output=True,
            output_device_index=self._index,
            start=False,
        )
        self._stream_format = (width, channels, rate)
        return self._stream

    def _close_stream(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
            self._stream_format = None
