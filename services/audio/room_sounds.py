"""Real sounds of a room that are not talk, from Debian packages, as a labelled set for ``manami perception eval``.

Each recording is real and redistributed by a Debian package (deploy/apt-packages.txt; ``make setup``
installs them), pinned here by SHA-256 like a model; licences as each package's copyright file gives them:

- music: the five music-on-hold pieces of ``asterisk-moh-opsound-wav`` (2.03, 8 kHz telephone-band
  music, as a small radio plays it; CC BY-SA 3.0: Paul Shuler (Macroform), Manolo Camp, Reno Project);
- doors: ``minetest-data`` (5.6.1)'s door sounds: a wooden door opening (CGEffex, modified by BlockMen)
  and closing (bennstir), a steel door opening and closing (HazMatt), all CC BY 3.0; a glass door's
  (SkeetMasterFunk69, CC0 1.0);
- a steady roar (the fan or hum case): ``minetest-data``'s furnace (iankath, freesound 173991, CC0 1.0);
- running water: ``minetest-data``'s stream (Yuval, freesound 197023, CC0 1.0).

A quiet room before each: every recording starts with 2 s of the line hiss of pyannote.audio's sample
(its first 6.6 s hold no speech; services/audio/speech_sample.py), the calibration that the audio
service records before a session, so the sound starts after it, as music or a door does in a room.
Every labels file is empty: no speech. The files are decoded and resampled to 16 kHz with sox.

``python -m services.audio.room_sounds DIR`` writes the set into DIR (then ``manami perception eval DIR``).
"""

from __future__ import annotations

import subprocess
import sys
import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.audio import speech_sample
from services.audio.backends.wavfile import read_wav_mono
from services.common.model_files import ModelFile

RATE = 16000
CALIBRATION_SECONDS = 2.0
MOH = Path("/usr/share/asterisk/moh")
MINETEST = Path("/usr/share/games/minetest/games/minetest_game/mods")
INSTALL = "it comes with the test set: make setup (deploy/apt-packages.txt)"


@dataclass(frozen=True)
class RoomSound:
    """One pinned recording of a Debian package, and the part of it the set uses (seconds)."""

    file: ModelFile
    path: Path
    start: float = 0.0
    seconds: float | None = None  # None: to its end

    def samples(self) -> np.ndarray:
        """Its part as 16 kHz mono 16-bit samples (sox decodes and resamples)."""
        source = self.file.verified(self.path)
        trim = ["trim", f"{self.start}"] + ([f"{self.seconds}"] if self.seconds is not None else [])
        command = ["sox", str(source), "-t", "raw", "-r", str(RATE), "-e", "signed", "-b", "16", "-c", "1", "-"]
        raw = subprocess.run([*command, *trim], capture_output=True, check=True, timeout=60).stdout
        return np.frombuffer(raw, dtype="<i2").astype(np.int16)


def _sound(package: str, path: Path, sha256: str, start: float = 0.0, seconds: float | None = None) -> RoomSound:
    file = ModelFile(
        name=f"room sounds: {package}'s {path.name}",
        package="",
        member=path.name,
        sha256=sha256,
        install=f"apt-get install {package}; {INSTALL}",
    )
    return RoomSound(file, path, start, seconds)


#: 14 s of each piece from 20 s in (past any quiet start; 4 trials, the last one hears 5 s of it)
MUSIC = tuple(
    _sound("asterisk-moh-opsound-wav", MOH / name, digest, start=20.0, seconds=14.0)
    for name, digest in (
        ("macroform-cold_day.wav", "716048b9913498c5416ed2df0d28b562b5c8017c07a030e19bb119b96d905b92"),
        ("macroform-robot_dity.wav", "018064be59d8830d495c948231aefa286369eaff9a289a112af09acf94b57445"),
        ("macroform-the_simplicity.wav", "ce642e2f083a9d2df94b252476f6a339c93a59882838fce5d4dd6afbdcf2cef9"),
        ("manolo_camp-morning_coffee.wav", "43540271262ebb37f5a760dea62686cc30dc379d85757a83f79b8bc0dce8bedb"),
        ("reno_project-system.wav", "6eab497384d54844e064125625ae6e147973de6a4b1e58fad87cf5aa095fbf92"),
    )
)
DOORS = tuple(
    _sound("minetest-data", MINETEST / "doors" / "sounds" / name, digest)
    for name, digest in (
        ("doors_door_open.ogg", "e256ed15794ef17a6a2df0c9a79b97e1e8e8d697ab063b4870a752ed4b791a73"),
        ("doors_door_close.ogg", "e556561e8463491639a59f5cebe2cbc7c9ee6967a9c2faf8f3df90a1931483d6"),
        ("doors_steel_door_open.ogg", "f77ae9b5590368ae23d2c4b1a1c5d2452c0e18b65961ab112661f90e63670f97"),
        ("doors_steel_door_close.ogg", "9d3b9c2009de3a39471deda9773bb8a72c0a38d53b0c390cb5685515c05fea83"),
        ("doors_glass_door_open.ogg", "5de408bd6f7c6afe5099dc3fe4727c8aff69342b7b008f231a3dbcc990a109c0"),
        ("doors_glass_door_close.ogg", "0c32629f52b13d8b4c739b8810ba6c51e02513100228b0bd0cf8aebdab57a739"),
    )
)
ROAR = _sound(
    "minetest-data",
    MINETEST / "default" / "sounds" / "default_furnace_active.ogg",
    "836257f33e61d0d6c7b0b52cc1af27922812abc7e8fe3f6c0313fe54e830de36",
)
WATER = _sound(
    "minetest-data",
    MINETEST / "env_sounds" / "sounds" / "env_sounds_water.1.ogg",
    "d9cb23c31187446dd64222f602283a32176e9ed2a1561ac26c164437446bf39f",
)
DOOR_GAP_SECONDS = 1.5  # of the hiss between two doors


def _hiss(seconds: float) -> np.ndarray:
    """``seconds`` of the sample's line hiss (its first 6 s, repeated as needed)."""
    samples, _ = read_wav_mono(speech_sample.SAMPLE_WAV.verified())  # 16 kHz, as pinned
    return np.resize(samples[: 6 * RATE], int(round(seconds * RATE))).astype(np.int16)


def _write_wav(path: Path, samples: np.ndarray) -> None:
    with wave.open(str(path), "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(2)
        out.setframerate(RATE)
        out.writeframes(samples.astype("<i2").tobytes())


def recordings() -> dict[str, dict[str, np.ndarray]]:
    """Each condition's recordings (name: samples), each after 2 s of hiss."""
    quiet = _hiss(CALIBRATION_SECONDS)
    doors = []
    for door in DOORS:
        doors += [door.samples(), _hiss(DOOR_GAP_SECONDS)]
    return {
        "music": {sound.path.stem: np.concatenate([quiet, sound.samples()]) for sound in MUSIC},
        "doors": {"doors": np.concatenate([quiet, *doors])},
        "roar": {ROAR.path.stem: np.concatenate([quiet, ROAR.samples()])},
        "water": {WATER.path.stem: np.concatenate([quiet, WATER.samples()])},
    }


def write_set(root: Path) -> Path:
    """The set in ``perception eval``'s layout: a folder a condition, each WAV with an empty labels file."""
    for condition, sounds in recordings().items():
        (root / condition).mkdir(parents=True, exist_ok=True)
        for name, samples in sounds.items():
            _write_wav(root / condition / f"{name}.wav", samples)
            (root / condition / f"{name}.txt").write_text("# no speech\n")
    return root


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python -m services.audio.room_sounds DIR")
    print(write_set(Path(sys.argv[1])))
