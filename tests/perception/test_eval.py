"""``manami perception eval`` on a small labelled set of real recordings and photographs.

The set is written in the test, in the documented layout (services/perception/evaluation.py), from
what the audio and vision tests already use, each redistributed by a public package:

- pyannote.audio 4.2.0's ``sample.wav`` with its ``sample.rttm`` (a real two-speaker telephone
  conversation, each turn labelled; MIT; services/audio/speech_sample.py), as it is (``quiet/``),
  with pink noise 5 dB under the speech (``noise-5db/``, the noise of tests/audio/test_vad.py), its
  first 6 s of line hiss with an empty labels file (``hiss/``), and with labels written from Silero's
  own verdicts on its first 15 s (``silero-labels/``, a ``start end`` text file);
- the camera conditions made from scikit-image's and matplotlib's public-domain portraits
  (services/vision/camera_conditions.py) in ``camera/happy/`` (the astronaut, who smiles) and
  ``camera/neutral/`` (Grace Hopper), and the five photographs without a face in ``faceless/no_face/``.

Hand-computed from the labels (the turns run from 6.69 s to 30 s with pauses under 0.5 s): after
the 2 s calibration 28 s are measured, and the nine trials start at 2, 5, ..., 26 s. The one at 2 s
hears [2, 5) without a turn: 0 s, score 0. The one at 5 s hears talk in every window up to [29, 32)
(it holds the last 1.0 s): 27 s, +2; those at 8, 11, 14, 17 and 20 s: 24, 21, 18, 15 and 12 s, +2;
those at 23 and 26 s: 9 and 6 s, +1. So the labels' scores are one 0, two +1 and six +2.
Real sounds that are not talk (music, doors, a roar, water: services/audio/room_sounds.py, from
Debian packages) are one set of their own, written by that module (the last test).
The faces' counts are those tests/vision/test_faces.py pins: YuNet finds 18 of 18 faces and none on
the five photographs without one; Haar misses three of each portrait and makes up one face.
Everything runs in this process except the one command-line test.
"""

from __future__ import annotations

import json
import pickle
import re
import shutil
import stat
import subprocess
import sys
import wave
from pathlib import Path

import cv2
import numpy as np
import pytest

from protocol.messages import Emotion
from services.audio import room_sounds, speech_sample
from services.audio.vad import CHUNK, SileroDetector
from services.cli import main
from services.perception.evaluation import (
    LABELS,
    Settings,
    as_json,
    evaluate,
    figure,
    find_conditions,
    labelled_mask,
    read_labels,
    table,
)
from services.vision.camera_conditions import FACELESS, camera_frames
from tests.audio.test_vad import as_int16, pink_noise, rms, write_wav
from tests.built_once import built_once
from tests.vision.test_faces import HAAR_MISSES

ROOT = Path(__file__).resolve().parents[2]
RATE = 16000
CALIBRATION = 2 * RATE
LABELS_SCORES = [1, 2, 6]  # trials whose labels give 0, +1, +2 (the docstring's hand count)
PORTRAIT_LABELS = {"astronaut": Emotion.HAPPY, "grace_hopper": Emotion.NEUTRAL}


def conversation() -> np.ndarray:
    if not speech_sample.installed():
        pytest.skip(f"{speech_sample.SAMPLE_WAV.name}: pyannote-audio is not installed; {speech_sample.INSTALL}")
    with wave.open(str(speech_sample.SAMPLE_WAV.verified()), "rb") as wav:
        return np.frombuffer(wav.readframes(wav.getnframes()), dtype="<i2").astype(np.int16)


def silero_segments(samples: np.ndarray) -> str:
    """Silero's own speech after the calibration, as 'start end' lines (sample-exact seconds)."""
    detector = SileroDetector()
    verdicts = detector.voiced(samples[CALIBRATION:])
    lines, start = [], None
    for index, voiced in enumerate([*verdicts, False]):
        if voiced and start is None:
            start = index
        elif not voiced and start is not None:
            begin, end = CALIBRATION + start * CHUNK, CALIBRATION + index * CHUNK
            lines.append(f"{begin / RATE!r} {end / RATE!r}")
            start = None
    return "# Silero VAD's own verdicts\n" + "\n".join(lines) + "\n"


def write_set(root: Path, conditions: tuple[str, ...]) -> Path:
    samples = conversation()
    turns = speech_sample.SAMPLE_TURNS.verified()
    if "quiet" in conditions:
        (root / "quiet").mkdir(parents=True)
        shutil.copy(speech_sample.SAMPLE_WAV.verified(), root / "quiet" / "conversation.wav")
        shutil.copy(turns, root / "quiet" / "conversation.rttm")
    if "noise-5db" in conditions:
        (root / "noise-5db").mkdir(parents=True)
        speech_level = rms(samples[labelled_mask(speech_sample.speech_turns(), len(samples), RATE)])
        noisy = as_int16(samples + pink_noise(len(samples), seed=7) * speech_level / 10 ** (5 / 20))
        write_wav(root / "noise-5db" / "conversation.wav", noisy, RATE)
        shutil.copy(turns, root / "noise-5db" / "conversation.rttm")
    if "hiss" in conditions:
        (root / "hiss").mkdir(parents=True)
        write_wav(root / "hiss" / "line.wav", samples[: 6 * RATE], RATE)
        (root / "hiss" / "line.txt").write_text("")
    if "silero-labels" in conditions:
        (root / "silero-labels").mkdir(parents=True)
        part = samples[: 15 * RATE]  # the first half is enough: 13 s measured, 4 trials
        write_wav(root / "silero-labels" / "conversation.wav", part, RATE)
        (root / "silero-labels" / "conversation.txt").write_text(silero_segments(part))
    for frame in camera_frames():
        if frame.face_centre is not None and "camera" in conditions:
            folder = root / "camera" / PORTRAIT_LABELS[frame.photo].value
        elif frame.face_centre is None and "faceless" in conditions:
            folder = root / "faceless" / "no_face"
        else:
            continue
        folder.mkdir(parents=True, exist_ok=True)
        # PNG: the very pixels the face tests see
        cv2.imwrite(str(folder / f"{frame.photo}-{frame.condition.replace(' ', '_')}.png"), frame.image)
    return root


def write_and_evaluate(folder: Path) -> None:
    """The labelled set in ``folder``/labelled, and what ``evaluate`` makes of it (pickled, beside it)."""
    root = write_set(folder / "labelled", ("quiet", "noise-5db", "hiss", "silero-labels", "camera", "faceless"))
    (folder / "results.pickle").write_bytes(pickle.dumps(evaluate(find_conditions(root))))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    # evaluated once for the run (7 s of CPU): each xdist worker that runs one of these tests reads it
    folder = built_once(tmp_path_factory, "perception-results", write_and_evaluate)
    return {result.name: result for result in pickle.loads((folder / "results.pickle").read_bytes())}


def test_each_condition_is_a_folder_with_its_recordings_and_photographs(results):
    assert list(results) == ["camera", "faceless", "hiss", "noise-5db", "quiet", "silero-labels"]
    counts = {name: (r.recordings, r.seconds, r.images) for name, r in results.items()}
    assert counts == {
        "camera": (0, 0.0, 18),
        "faceless": (0, 0.0, len(FACELESS)),
        "hiss": (1, 4.0, 0),
        "noise-5db": (1, 28.0, 0),
        "quiet": (1, 28.0, 0),
        "silero-labels": (1, 13.0, 0),
    }
    assert set(results["quiet"].talk) == {"silero", "energy"} and not results["quiet"].faces
    assert set(results["camera"].faces) == {"yunet", "haar"} and not results["camera"].talk


def test_silero_against_the_conversations_labels(results):
    silero = results["quiet"].talk["silero"]
    # tests/audio/test_vad.py measured 0.993 and 0.986 over the whole 30 s; here after the calibration
    assert silero.precision >= 0.97 and silero.recall >= 0.97
    assert silero.f1 == pytest.approx(2 * silero.precision * silero.recall / (silero.precision + silero.recall))
    assert silero.true_positive + silero.false_negative == 22.46  # the turns after 2 s, overlaps once
    assert silero.confusion.tolist() == [[1, 0, 0], [0, 2, 0], [0, 0, 6]]


def test_labels_made_from_silero_are_matched_exactly(results):
    silero = results["silero-labels"].talk["silero"]
    assert (silero.precision, silero.recall, silero.f1) == (1.0, 1.0, 1.0)
    assert silero.false_positive == silero.false_negative == 0.0
    assert silero.right == silero.trials == 4


def test_in_noise_5_db_under_the_speech_silero_keeps_the_score_and_the_energy_rule_hears_nothing(results):
    silero, energy = results["noise-5db"].talk["silero"], results["noise-5db"].talk["energy"]
    assert silero.confusion.tolist() == [[1, 0, 0], [0, 2, 0], [0, 0, 6]]
    assert silero.f1 >= 0.95
    # calibrated on the noise itself, the threshold is over the speech: every trial heard as 0
    assert energy.confusion.tolist() == [[1, 0, 0], [2, 0, 0], [6, 0, 0]]
    assert energy.recall < 0.05


def test_the_energy_rule_runs_the_same_trials(results):
    for condition in ("quiet", "noise-5db"):
        assert results[condition].talk["energy"].confusion.sum(axis=1).tolist() == LABELS_SCORES


def test_a_recording_without_speech_has_no_recall_and_one_trial_of_score_0(results):
    silero = results["hiss"].talk["silero"]
    assert silero.recall is None and silero.false_negative == 0.0
    assert silero.confusion.tolist() == [[1, 0, 0], [0, 0, 0], [0, 0, 0]]


def test_faces_found_and_made_up_per_detector(results):
    yunet, haar = results["camera"].faces["yunet"], results["camera"].faces["haar"]
    assert (yunet.found, yunet.with_face, yunet.detection_rate) == (18, 18, 1.0)
    assert (haar.found, haar.with_face) == (18 - len(HAAR_MISSES), 18)
    no_face = LABELS.index("no_face")
    for photo, label in PORTRAIT_LABELS.items():
        row = LABELS.index(label.value)
        assert haar.confusion[row, no_face] == sum(1 for missed, _ in HAAR_MISSES if missed == photo)
        assert yunet.confusion[row, no_face] == 0
    # the light model reads the astronaut's smile wherever YuNet finds her (tests/vision/test_faces.py)
    assert yunet.confusion[LABELS.index("happy"), LABELS.index("happy")] == 9
    assert yunet.emotion_right >= 9 and yunet.without_face == 0 and yunet.false_faces == 0

    yunet, haar = results["faceless"].faces["yunet"], results["faceless"].faces["haar"]
    assert (yunet.found, yunet.with_face, yunet.detection_rate) == (0, 0, None)
    assert (yunet.false_faces, yunet.without_face) == (0, len(FACELESS))
    assert (haar.false_faces, haar.without_face) == (1, len(FACELESS))  # among the coins


def test_the_table_and_the_json_give_the_same_figures(results):
    ordered = list(results.values())
    text = table(ordered)
    assert "  yunet     18/18      -            " in text
    assert "  haar      0/0" not in text and "  haar      -          1/5          -" in text
    assert "  silero    -          -       -      1/1                0: 1 0 0  1: 0 0 0  2: 0 0 0" in text
    data = as_json(ordered, Settings())
    assert data["settings"] == {"calibration_seconds": 2.0, "vad_threshold": 0.5, "threshold_factor": 4.0}
    quiet = data["conditions"]["quiet"]["talk"]["silero"]
    assert quiet["score_confusion"]["counts"] == [[1, 0, 0], [0, 2, 0], [0, 0, 6]] and quiet["score_right"] == 9
    assert quiet["recall"] == round(results["quiet"].talk["silero"].recall, 4)
    faceless = data["conditions"]["faceless"]["faces"]["haar"]
    assert (faceless["false_faces"], faceless["detection_rate"]) == (1, None)
    assert faceless["emotion_confusion"]["labels"] == [e.value for e in Emotion]
    json.dumps(data)  # plain data throughout


def test_the_plot_has_a_bar_per_detector_and_condition_and_is_private(results, tmp_path):
    ordered = list(results.values())
    path = tmp_path / "eval.png"
    drawn = figure(ordered, path=path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and path.read_bytes()[:4] == b"\x89PNG"
    f1, right, found, made_up = drawn.axes
    heights = [bar.get_height() for bar in f1.patches]
    assert len(heights) == 2 * len(ordered)  # silero's bars, then the energy rule's, one a condition
    assert heights[ordered.index(results["silero-labels"])] == 1.0
    assert np.isnan(heights[ordered.index(results["camera"])])  # no recording there
    assert [bar.get_height() for bar in found.patches][ordered.index(results["camera"])] == 1.0
    assert [bar.get_height() for bar in made_up.patches][len(ordered) + ordered.index(results["faceless"])] == 0.2


def test_the_labels_files(tmp_path):
    text = tmp_path / "a.txt"
    text.write_text("# made in Audacity\n0.5\t1.25\tspeech\n\n2 3  # a comment\n")
    assert read_labels(text) == [(0.5, 1.25), (2.0, 3.0)]
    rttm = tmp_path / "a.rttm"
    rttm.write_text("SPKR-INFO a 1 <NA> <NA> <NA> unknown x <NA> <NA>\nSPEAKER a 1 1.5 0.25 <NA> <NA> x <NA> <NA>\n")
    assert read_labels(rttm) == [(1.5, 1.75)]


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("a.txt", "1.0\n", r"a.txt:1: expected 'start end' in seconds, not '1.0'"),
        ("a.txt", "0 1\n3 2\n", r"a.txt:2: a segment needs 0 <= start <= end, not 3 2"),
        ("a.rttm", "SPEAKER a 1 x 0.5\n", r"a.rttm:1: a SPEAKER line needs its onset and duration"),
    ],
)
def test_a_bad_labels_line_is_named(tmp_path, name, content, message):
    (tmp_path / name).write_text(content)
    with pytest.raises(ValueError, match=message):
        read_labels(tmp_path / name)


@pytest.mark.parametrize(
    ("files", "message"),
    [
        ((), "no labelled recording"),
        (("quiet/a.wav",), r"quiet/a.wav: needs one labels file, a.rttm or a.txt \(found none\)"),
        (("quiet/a.wav", "quiet/a.txt", "quiet/a.rttm"), r"\(found a.rttm and a.txt\)"),
        (("quiet/smiling/x.png",), r"quiet/smiling: a folder in a condition is named by its photographs' label"),
        (("quiet/x.png",), r"quiet/x.png: a photograph goes in a folder named by its label"),
        (("x.png", ".git/HEAD"), r"/x.png: a photograph goes in a folder named by its label"),
    ],
)
def test_a_set_not_in_the_layout_is_one_line_naming_what_is_wrong(tmp_path, capsys, files, message):
    for name in files:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("")
    assert main(["perception", "eval", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("manami perception: ") and error.count("\n") == 1
    assert re.search(message, error), error


def test_the_plot_of_a_run_before_is_not_taken_for_a_photograph(tmp_path):
    (tmp_path / "quiet").mkdir()
    (tmp_path / "quiet" / "a.wav").write_bytes(b"")
    (tmp_path / "quiet" / "a.txt").write_text("1 2\n")
    (tmp_path / "perception-eval.png").write_bytes(b"")
    (condition,) = find_conditions(tmp_path)
    assert (condition.name, condition.recordings[0].turns, condition.images) == ("quiet", [(1.0, 2.0)], ())


@pytest.mark.process
def test_the_command_prints_json_and_writes_the_plot(tmp_path):
    root = write_set(tmp_path / "set", ("hiss",))  # no photograph: no face model to load, a few seconds
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "perception", "eval", str(root), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["plot"] == str(root / "perception-eval.png")
    assert stat.S_IMODE((root / "perception-eval.png").stat().st_mode) == 0o600
    assert data["conditions"]["hiss"]["talk"]["silero"]["score_confusion"]["counts"] == [
        [1, 0, 0],
        [0, 0, 0],
        [0, 0, 0],
    ]
    assert list(data["conditions"]) == ["hiss"] and data["settings"]["calibration_seconds"] == 2.0


@pytest.mark.process  # sox decodes and resamples the packages' recordings
def test_real_sounds_that_are_not_talk_give_silero_a_score_of_0(tmp_path):
    """services/audio/room_sounds.py's set: music, six doors, a steady roar, running water (Debian's
    packages), each after 2 s of line hiss. The trials are one a 3 s window measured: 14 s of each of
    the five pieces of music (4 each), the doors' 11.7 s (3), the roar's 10 s (3), the water's 6 s (2).
    Silero hears no speech in any of them, so every trial's score is 0 (the labels': no speech); the
    energy rule, calibrated on the hiss, takes each loud part for talk."""
    missing = [s.path for s in (*room_sounds.MUSIC, *room_sounds.DOORS, room_sounds.ROAR, room_sounds.WATER)]
    if not all(path.is_file() for path in missing):
        pytest.skip(f"the room sounds' Debian packages are not installed; {room_sounds.INSTALL}")
    conversation()  # the hiss before each: pyannote's sample
    results = {r.name: r for r in evaluate(find_conditions(room_sounds.write_set(tmp_path / "room")))}
    trials = {"doors": 3, "music": 20, "roar": 3, "water": 2}
    assert {name: r.talk["silero"].confusion.tolist() for name, r in results.items()} == {
        name: [[count, 0, 0], [0, 0, 0], [0, 0, 0]] for name, count in trials.items()
    }
    assert all(r.talk["silero"].false_positive == 0.0 for r in results.values())  # not one chunk voiced
    assert {name: r.talk["energy"].confusion[0].tolist() for name, r in results.items()} == {
        "doors": [0, 2, 1],
        "music": [0, 10, 10],  # the trials from 0 and 3 s hear 12 and 9 s or more: +2; from 6 and 9 s: +1
        "roar": [0, 2, 1],
        "water": [1, 1, 0],  # the trial from 3 s hears the last 3 s of water alone: 0
    }
