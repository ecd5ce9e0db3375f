"""Silero VAD (v6, MIT) on onnxruntime: which 32 ms chunks of 16 kHz sound are speech.

The model is package data (``services/audio/models``, with its licence): byte for byte the
``silero_vad/data/silero_vad_16k_op15.onnx`` of the ``silero-vad`` 6.2.3 wheel, its 16 kHz-only
export (the same outputs as the default ``silero_vad.onnx``, half its size). It is pinned by
SHA-256 and checked when it is loaded (services/common/model_files.py).

It runs as Silero's own ``OnnxWrapper`` runs it, in NumPy (no torch): 512 samples a call, each
with the last 64 samples before it as context, and the recurrent state carried from call to call.
A chunk is speech when its probability reaches ``threshold``; once in speech, it stays speech
until the probability falls under ``threshold - 0.15`` (Silero's ``neg_threshold``), so the short
dips inside a word do not split it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from services.common.model_files import ModelFile, ModelMissing
from services.common.options import OptionError

SAMPLE_RATE = 16000
CHUNK = 512  # samples a call at 16 kHz (32 ms): the only size the model takes
CONTEXT = 64  # samples of the chunk before, prepended to each call
STATE_SHAPE = (2, 1, 128)
EXIT_MARGIN = 0.15  # speech ends under threshold - 0.15 (Silero's neg_threshold)

#: the shipped model, pinned by its SHA-256
SILERO_VAD = ModelFile(
    name="audio: Silero VAD v6 (silero_vad_16k_op15.onnx from silero-vad 6.2.3)",
    package="services.audio",
    member="models/silero_vad_16k_op15.onnx",
    sha256="7ed98ddbad84ccac4cd0aeb3099049280713df825c610a8ed34543318f1b2c49",
    install="it is package data of manami: reinstall manami (pip install --force-reinstall manami), "
    "or choose the energy rule with --set audio.options.detector=energy",
)


def _session(path: Path, threads: int) -> Any:
    try:
        import onnxruntime
    except ImportError:
        raise ModelMissing(
            "audio: Silero VAD needs onnxruntime: pip install onnxruntime (or the robot extra: pip install "
            "'manami[robot]'), or choose the energy rule with --set audio.options.detector=energy"
        ) from None
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3  # its notices about unused initialisers are not ours to print
    return onnxruntime.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])


def vad_threshold_choice(owner: str, value: float) -> float:
    """Silero VAD's speech probability threshold, strictly between 0 and 1."""
    if not isinstance(value, int | float) or not 0.0 < value < 1.0:
        raise OptionError(f"{owner}: option 'vad_threshold' must be between 0 and 1, not {value!r}")
    return float(value)


class SileroDetector:
    """A voice detector (services.audio.talk.VoiceDetector) on Silero VAD: one verdict per 512 samples."""

    frame_length = CHUNK

    def __init__(self, threshold: float = 0.5, threads: int = 1, model_path: Path | None = None) -> None:
        self.threshold = vad_threshold_choice("audio", threshold)
        self.exit_threshold = max(0.01, self.threshold - EXIT_MARGIN)
        self.model_path = SILERO_VAD.verified(model_path)
        self._session = _session(self.model_path, threads)
        self._rate = np.array(SAMPLE_RATE, dtype=np.int64)
        self.reset()

    def describe(self) -> str:
        return f"Silero VAD, speech from probability {self.threshold:g} ({SILERO_VAD.describe()})"

    def reset(self) -> None:
        """Forget the sound before: a new measurement starts from silence."""
        self._state = np.zeros(STATE_SHAPE, dtype=np.float32)
        self._context = np.zeros((1, CONTEXT), dtype=np.float32)
        self._speaking = False

    def probabilities(self, samples: np.ndarray) -> np.ndarray:
        """Speech probability of each whole 512-sample chunk of 16-bit ``samples`` (a tail is left out)."""
        count = len(samples) // CHUNK
        chunks = np.asarray(samples[: count * CHUNK], dtype=np.float32).reshape(count, CHUNK) / 32768.0
        found = np.empty(count, dtype=np.float32)
        for index, chunk in enumerate(chunks):
            heard = np.concatenate((self._context, chunk[np.newaxis, :]), axis=1)
            output, self._state = self._session.run(None, {"input": heard, "state": self._state, "sr": self._rate})
            self._context = heard[:, -CONTEXT:]
            found[index] = output[0, 0]
        return found

    def voiced(self, samples: np.ndarray) -> np.ndarray:
        """Whether each whole chunk of ``samples`` is speech (with the exit margin)."""
        probabilities = self.probabilities(samples)
        verdicts = np.empty(len(probabilities), dtype=bool)
        for index, probability in enumerate(probabilities):
            self._speaking = probability >= (self.exit_threshold if self._speaking else self.threshold)
            verdicts[index] = self._speaking
        return verdicts


def resample(samples: np.ndarray, rate: int, to: int = SAMPLE_RATE) -> np.ndarray:
    """16-bit ``samples`` at ``rate`` Hz as ``to`` Hz (band-limited, through the FFT), for a whole recording."""
    if rate == to:
        return np.asarray(samples, dtype=np.int16)
    length = int(round(len(samples) * to / rate))
    spectrum = np.fft.rfft(np.asarray(samples, dtype=np.float64))
    kept = length // 2 + 1
    if kept <= len(spectrum):
        spectrum = spectrum[:kept]
    else:
        spectrum = np.concatenate((spectrum, np.zeros(kept - len(spectrum), dtype=spectrum.dtype)))
    out = np.fft.irfft(spectrum, n=length) * (length / max(1, len(samples)))
    return np.clip(np.round(out), -32768, 32767).astype(np.int16)
