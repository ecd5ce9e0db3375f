"""A real labelled conversation for the audio tests and benchmarks, from a pinned wheel.

pyannote.audio 4.2.0 (licence MIT: Copyright (c) 2024-2025 CNRS, 2026- pyannoteAI) ships
``pyannote/audio/sample/sample.wav``, 30 s of a two-speaker telephone conversation (16 kHz, 16-bit
mono), and ``sample.rttm``, each speaker turn labelled. The dev extra's set-up installs that wheel
from the lock without its dependencies (the ``speech-samples`` group; only these two files are
read, pyannote is never imported), and both are pinned here by SHA-256 like a model.
"""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np

from services.common.model_files import ModelFile

INSTALL = "it comes with the dev extra: make setup (the speech-samples group of pyproject.toml)"

SAMPLE_WAV = ModelFile(
    name="audio tests: pyannote.audio's sample.wav",
    package="pyannote-audio",
    member="pyannote/audio/sample/sample.wav",
    sha256="c319b4abca767b124e41432d364fd7df006cb26bb79d09326c487d606a134e6e",
    install=INSTALL,
    distribution=True,
)
SAMPLE_TURNS = ModelFile(
    name="audio tests: pyannote.audio's sample.rttm",
    package="pyannote-audio",
    member="pyannote/audio/sample/sample.rttm",
    sha256="d78fe62c69d8e6dcbb42c26adfce83faccb374c5a1e6d987fe37f85f1c173c87",
    install=INSTALL,
    distribution=True,
)


def installed() -> bool:
    return SAMPLE_WAV.path() is not None


def rttm_turns(text: str, source: str = "RTTM") -> list[tuple[float, float]]:
    """Each speaker turn's (start, end) in seconds from RTTM text (``SPEAKER uri channel onset duration ...``;
    lines of other types are left out). A line that is not one is a ``ValueError`` naming ``source`` and it."""
    turns = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0] != "SPEAKER":
            continue
        try:
            onset, duration = float(fields[3]), float(fields[4])
        except (IndexError, ValueError):
            raise ValueError(
                f"{source}:{number}: a SPEAKER line needs its onset and duration (fields 4 and 5)"
            ) from None
        if not (onset >= 0.0 and duration >= 0.0):
            raise ValueError(f"{source}:{number}: onset {fields[3]} and duration {fields[4]} must be >= 0")
        turns.append((onset, onset + duration))
    return turns


def speech_turns() -> list[tuple[float, float]]:
    """Each labelled turn's (start, end) in seconds, from the sample's RTTM."""
    path = SAMPLE_TURNS.verified()
    return rttm_turns(path.read_text(), str(path))


#: the browser tests' microphone (services/web/fake_media.py's Chromium plays it once, from when the
#: page opens the microphone): the sample from 3 s to 18 s, 3.69 s of the line's hiss and then 11.2 s of
#: two people talking, and silence after it to the end
CONVERSATION = (3.0, 18.0)
TAIL_SILENCE = 90.0


def conversation_wav(path: Path) -> list[tuple[float, float]]:
    """Write the browser tests' microphone WAV; returns its labelled speech turns, (start, end) in s of it."""
    from services.audio.backends.wavfile import read_wav_mono

    samples, rate = read_wav_mono(SAMPLE_WAV.verified())
    first, last = CONVERSATION
    part = samples[int(first * rate) : int(last * rate)]
    with wave.open(str(path), "wb") as target:
        target.setnchannels(1)
        target.setsampwidth(2)
        target.setframerate(rate)
        target.writeframes(np.concatenate([part, np.zeros(int(TAIL_SILENCE * rate), np.int16)]).tobytes())
    return [
        (max(start, first) - first, min(end, last) - first)
        for start, end in speech_turns()
        if start < last and end > first
    ]
