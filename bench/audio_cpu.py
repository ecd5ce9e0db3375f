"""Microphone back-end: CPU while listening at 16 kHz, as a share of one core.

Target: under 5% of one core. Method: PyAudioTalkSensor reads through real PyAudio, PortAudio and
ALSA from a file-backed capture device (no sound card here). That device is not clocked (reads
return at once), so the figure is CPU seconds of the whole process (all threads, getrusage)
divided by the seconds of audio listened to: on a real microphone reads wait for the sound, and
this is the share of a core the listening takes. 60 s of speech-like sound (the maximum), at two
read sizes. A second figure paces the WAV-file source in real time (sleeping between reads, as a
microphone makes the reader wait) and divides its CPU by the wall time. Both with the energy rule
(the sound is noise shaped like syllables, which Silero VAD rightly does not take for talk): this is
the cost of reading and counting; Silero VAD's own is bench.audio_vad. Not included: the bus
session of the audio service process.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
import wave
from pathlib import Path

import numpy as np

RATE = 16000
TARGET = 0.05


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _speechlike(seconds: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE)) / RATE
    syllables = (np.sin(2 * np.pi * 4 * t) > -0.3).astype(float)  # 4 syllables a second with gaps
    return (rng.normal(0, 2000, t.size) * syllables).astype(np.int16)


def main(argv: list[str] | None = None) -> int:
    from bench.common import machine_line
    from services.audio.backends.hardware import PyAudioTalkSensor, MicrophoneOptions
    from services.audio.backends.wavfile import WavFileTalkSensor, WavOptions
    from services.common.alsa_file_pcm import alsa_config_path, write_file_pcm_config

    print(machine_line("pyaudio", "numpy"))
    calibration = np.random.default_rng(0).normal(0, 30, 2 * RATE).astype(np.int16)
    talk = _speechlike(63.0, 1)
    verdict = 0
    with tempfile.TemporaryDirectory() as folder:
        capture = Path(folder) / "mic.raw"
        config = write_file_pcm_config(
            Path(folder) / "asound.conf", capture=capture, playback=Path(folder) / "speaker.raw"
        )
        os.environ["ALSA_CONFIG_PATH"] = alsa_config_path(config)
        for chunk_seconds in (0.1, 0.032):
            np.concatenate((calibration, talk)).astype("<i2").tofile(capture)
            with PyAudioTalkSensor(
                MicrophoneOptions(device="mic", calibration_seconds=2.0, chunk_seconds=chunk_seconds, detector="energy")
            ) as sensor:
                before = _cpu()
                seconds = sensor.talk_seconds(step=1, timeout=120.0)
                used = _cpu() - before
            share = used / seconds
            met = share < TARGET
            verdict |= not met
            print(
                f"pyaudio, reads of {chunk_seconds * 1000:.0f} ms: listened {seconds:.0f} s, CPU {used * 1000:.1f} ms "
                f"-> {share * 100:.2f}% of one core; target < {TARGET * 100:.0f}%: {'met' if met else 'MISSED'}"
            )

        wav_path = Path(folder) / "talk.wav"
        with wave.open(str(wav_path), "wb") as wav:
            wav.setnchannels(1)
            wav.setsampwidth(2)
            wav.setframerate(RATE)
            wav.writeframes(np.concatenate((calibration, talk[: 10 * RATE])).astype("<i2").tobytes())
        with WavFileTalkSensor(
            WavOptions(path=str(wav_path), realtime=True, max_seconds=9.0, detector="energy")
        ) as sensor:
            before, start = _cpu(), time.monotonic()
            seconds = sensor.talk_seconds(step=1, timeout=30.0)
            used, wall = _cpu() - before, time.monotonic() - start
        print(
            f"wav source paced in real time: {seconds:.0f} s of talk in {wall:.1f} s wall, CPU {used * 1000:.1f} ms "
            f"-> {used / wall * 100:.2f}% of one core"
        )
    return verdict


if __name__ == "__main__":
    raise SystemExit(main())
