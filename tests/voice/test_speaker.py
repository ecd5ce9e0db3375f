"""The speaker back-end through real PyAudio into an ALSA file-backed playback device, and the voice
files ``manami voices`` makes with espeak-ng."""

import os
import shutil
import wave
from pathlib import Path

import numpy as np
import pytest

from protocol.catalogue import Action, Motion
from services.cli import main
from services.common.alsa_file_pcm import alsa_config_path, write_file_pcm_config
from services.voice.backends.hardware import PyAudioSpeaker, VoiceFileMissing, SpeakerOptions
from services.voice.voices import build_voices

needs_espeak = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng (deploy/apt-packages.txt)")

CATALOGUE_TOML = """
version = 1
categories = ["greeting", "jokes"]
[[actions]]
id = "greet_hello"
category = "greeting"
words = "Hello! It's so nice to see you."
motion = "wave_right"
[[actions]]
id = "joke_owl"
category = "jokes"
words = "Why do owls never get lost? They always know whooo they are."
motion = "nod"
"""


@pytest.fixture
def catalogue_file(tmp_path):
    path = tmp_path / "catalogue.toml"
    path.write_text(CATALOGUE_TOML)
    return path


@pytest.fixture
def speaker_file(tmp_path, monkeypatch):
    playback = tmp_path / "speaker.raw"
    config = write_file_pcm_config(tmp_path / "asound.conf", capture=tmp_path / "mic.raw", playback=playback)
    (tmp_path / "mic.raw").write_bytes(b"")
    monkeypatch.setenv("ALSA_CONFIG_PATH", alsa_config_path(config))
    return playback


def frames_of(path) -> np.ndarray:
    with wave.open(str(path), "rb") as wav:
        assert (wav.getsampwidth(), wav.getnchannels()) == (2, 1)
        return np.frombuffer(wav.readframes(wav.getnframes()), dtype="<i2")


@needs_espeak
@pytest.mark.process
def test_manami_voices_makes_missing_files_and_keeps_existing_ones(tmp_path, catalogue_file, capsys):
    out = tmp_path / "voices"
    assert main(["voices", "--catalogue", str(catalogue_file), "--out", str(out)]) == 0
    assert "made 2, kept 0" in capsys.readouterr().out
    for name in ("greet_hello", "joke_owl"):
        with wave.open(str(out / f"{name}.wav"), "rb") as wav:
            seconds = wav.getnframes() / wav.getframerate()
        assert 1.0 < seconds < 8.0  # a sentence of speech
    recorded = out / "joke_owl.wav"
    stamp = recorded.stat().st_mtime_ns
    assert main(["voices", "--catalogue", str(catalogue_file), "--out", str(out)]) == 0
    assert "made 0, kept 2" in capsys.readouterr().out
    assert recorded.stat().st_mtime_ns == stamp
    assert sorted(p.name for p in out.iterdir()) == ["greet_hello.wav", "joke_owl.wav"]  # no temporary left


@needs_espeak
@pytest.mark.process
def test_the_readmes_japanese_voices_command_makes_every_voice(tmp_path, capsys):
    """`manami voices --catalogue deploy/catalogue-ja.toml --voice ja --out DIR`, as docs/deployment.md gives it."""
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "voices"
    assert (
        main(["voices", "--catalogue", str(root / "deploy" / "catalogue-ja.toml"), "--voice", "ja", "--out", str(out)])
        == 0
    )
    assert "made 45, kept 0" in capsys.readouterr().out
    for path in out.iterdir():
        with wave.open(str(path), "rb") as wav:
            assert 0.5 < wav.getnframes() / wav.getframerate() < 30.0, path  # a spoken line
    assert len(list(out.glob("*.wav"))) == 45


@needs_espeak
@pytest.mark.process
def test_say_plays_the_whole_voice_file(tmp_path, catalogue_file, speaker_file):
    from protocol.catalogue import load_catalogue

    catalogue = load_catalogue(catalogue_file)
    build_voices(catalogue, tmp_path / "voices")
    action = catalogue.action("greet_hello")
    expected = frames_of(tmp_path / "voices" / "greet_hello.wav")
    with PyAudioSpeaker(SpeakerOptions(voices_dir=str(tmp_path / "voices"), device="speaker")) as speaker:
        speaker.say(action)
    played = np.fromfile(speaker_file, dtype="<i2")
    # what was played is the file's samples, then at most one buffer of padding silence
    assert np.array_equal(played[: len(expected)], expected)
    assert not np.any(played[len(expected) :])


@needs_espeak
@pytest.mark.process
def test_lines_said_one_after_another_are_all_played_in_order(tmp_path, catalogue_file, speaker_file):
    from protocol.catalogue import load_catalogue

    catalogue = load_catalogue(catalogue_file)
    build_voices(catalogue, tmp_path / "voices")
    order = ["joke_owl", "greet_hello", "joke_owl"]
    with PyAudioSpeaker(SpeakerOptions(voices_dir=str(tmp_path / "voices"), device="speaker")) as speaker:
        for name in order:
            speaker.say(catalogue.action(name))
    played = speaker_file.read_bytes()
    position = 0
    for name in order:
        found = played.find(frames_of(tmp_path / "voices" / f"{name}.wav").tobytes(), position)
        assert found >= position, f"{name} not played after byte {position}"
        position = found + 1


def test_a_missing_voice_file_is_skipped_or_refused(tmp_path, speaker_file):
    action = Action(id="joke_missing", category="jokes", words="...", motion=Motion.NOD)
    with PyAudioSpeaker(SpeakerOptions(voices_dir=str(tmp_path), device="speaker")) as speaker:
        speaker.say(action)  # logged, silent
    assert not speaker_file.exists() or os.path.getsize(speaker_file) == 0
    with PyAudioSpeaker(SpeakerOptions(voices_dir=str(tmp_path), device="speaker", missing="error")) as speaker:
        with pytest.raises(VoiceFileMissing, match=r"joke_missing.wav is missing; run `manami voices"):
            speaker.say(action)


def test_bad_option_is_named():
    from services.common.options import OptionError

    with pytest.raises(OptionError, match="'missing'"):
        PyAudioSpeaker(SpeakerOptions(missing="shout"))
