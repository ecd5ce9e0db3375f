"""Silero VAD: CPU as a share of one core per second of audio, beside the energy rule.

Target: at most 1% of one core (issue 20). Method: the talk meter (services/audio/talk.py) is fed
60 s of sound in reads of 0.1 s, as the microphone and WAV back-ends feed it, and the CPU seconds
of the whole process (all threads: onnxruntime's too, getrusage) are divided by the seconds of
audio. The sound is the real conversation of pyannote.audio's sample (its 23 s of talk, looped;
services/audio/speech_sample.py), or pink noise when that is not installed: the model's cost is the same
for any sound, one run per 32 ms. Three runs; the median. Also: the time to check and load the
model (the audio service's start), and the talk each detector counted.
"""

from __future__ import annotations

import resource
import statistics
import time
import wave

import numpy as np

RATE = 16000
SECONDS = 60.0
READ = 1600  # 0.1 s, the back-ends' chunk_seconds
TARGET = 0.01


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _sound() -> tuple[np.ndarray, str]:
    from services.audio import speech_sample

    if speech_sample.installed():
        with wave.open(str(speech_sample.SAMPLE_WAV.verified()), "rb") as wav:
            talk = np.frombuffer(wav.readframes(wav.getnframes()), dtype="<i2")[int(6.6 * RATE) :]
        return np.resize(talk, int(SECONDS * RATE)).astype(np.int16), "pyannote.audio's sample conversation, looped"
    spectrum = np.fft.rfft(np.random.default_rng(0).normal(size=int(SECONDS * RATE)))
    spectrum[1:] /= np.sqrt(np.arange(1, len(spectrum)))
    noise = np.fft.irfft(spectrum, n=int(SECONDS * RATE))
    return (noise / np.std(noise) * 2000).astype(np.int16), "pink noise (pyannote-audio is not installed)"


def main(argv: list[str] | None = None) -> int:
    from bench.common import machine_line
    from services.audio.talk import EnergyDetector, TalkMeter, TalkRule
    from services.audio.vad import SILERO_VAD, SileroDetector

    print(machine_line("onnxruntime", "numpy"))
    sound, what = _sound()
    print(f"sound: {SECONDS:.0f} s of {what}, fed in reads of {READ / RATE * 1000:.0f} ms")
    start = time.perf_counter()
    silero = SileroDetector()
    print(f"model: {SILERO_VAD.describe()}, checked and loaded in {(time.perf_counter() - start) * 1000:.0f} ms")
    rule = TalkRule(sample_rate=RATE, max_seconds=SECONDS)
    verdict = 0
    for name, detector in (("silero", silero), ("energy", EnergyDetector(300.0, rule.frame_length))):
        shares, talk = [], 0.0
        for _ in range(3):
            meter = TalkMeter(detector, rule)
            before = _cpu()
            for at in range(0, len(sound), READ):
                if meter.feed(sound[at : at + READ]):
                    break
            shares.append((_cpu() - before) / meter.seconds_heard)
            talk = meter.talk_seconds
        share = statistics.median(shares)
        line = f"{name}: {share * 100:.2f}% of one core per second of audio (runs: " + ", ".join(
            f"{s * 100:.2f}%" for s in shares
        )
        line += f"); talk counted {talk:.0f} s"
        if name == "silero":
            met = share <= TARGET
            verdict |= not met
            line += f"; target <= {TARGET * 100:.0f}%: {'met' if met else 'MISSED'}"
        print(line)
    return verdict


if __name__ == "__main__":
    raise SystemExit(main())
