"""How well talk and faces are found on a researcher's own labelled recordings (``manami perception eval``).

The folder holds one subfolder per condition (``quiet/``, ``noise-5db/``, ...; recordings and label
folders directly in it are a condition named after it). A condition holds:

- WAV recordings (16-bit PCM), each with a labels file of its speech beside it, of the same name:
  ``NAME.rttm`` (RTTM, as pyannote's sample: the ``SPEAKER`` lines' onset and duration) or
  ``NAME.txt`` (``start end`` in seconds, one segment a line; ``#`` comments; more fields after the
  two are left out, so Audacity's label export works as it is). An empty labels file: no speech.
  As the WAV back-end hears a file, its first ``calibration_seconds`` (2) are the room with nobody
  talking: the energy rule's threshold comes from them, and both detectors are measured after them.
- folders named by label, each holding photographs (PNG, JPEG, BMP): an emotion
  (``happy/``, ``neutral/``, ... the values of ``protocol.messages.Emotion``) or ``no_face/``;
  a photograph outside one is an error (the plot's default file, ``perception-eval.png`` in the
  folder itself, is not a photograph), and folders whose name starts with a dot are left out.

Per condition and per detector it gives:

- talk detection: precision, recall and F1 of each detector frame's verdict (Silero's 32 ms chunks,
  the energy rule's 20 ms frames) against the labels, counted sample by sample;
- the talk score the learner would receive (0 / +1 / +2), in trials: one starting at each 3 s
  window of the recording after the calibration, heard to its end by ``TalkMeter`` as the audio
  service hears a step (the detector reset, the end of the file followed by silence:
  ``measure_talk``), against the same meter run on the labels (a window is talk with at least 0.3 s
  labelled); ``talk_score`` makes both a score; a table of labels' score by heard score;
- faces, per face detector (YuNet, Haar) with the light emotion model, each photograph read as
  the robot reads a frame: the share of photographs with a face where one is found, the faces
  found on photographs without one, and the emotion read against the label (``no_face`` included).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from protocol.messages import EMOTIONS, Emotion
from protocol.sensors import talk_score
from services.audio.backends.wavfile import read_wav_mono
from services.audio.speech_sample import rttm_turns
from services.audio.talk import DETECTORS, TalkRule, VoiceDetector, measure_talk, open_detector
from services.audio.vad import SAMPLE_RATE as VAD_RATE
from services.audio.vad import resample
from services.common.private_files import write_private
from services.vision.faces import FACE_DETECTORS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

LABEL_SUFFIXES = (".rttm", ".txt")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
LABELS = tuple(emotion.value for emotion in EMOTIONS)
TALK_SCORES = (0, 1, 2)
PLOT = "perception-eval.png"  # the plot's default name, in the folder itself (not a photograph of the set)
Turns = list[tuple[float, float]]


@dataclass(frozen=True)
class Recording:
    path: Path
    turns: Turns  # labelled speech: (start, end) in seconds


@dataclass(frozen=True)
class LabelledImage:
    path: Path
    label: Emotion


@dataclass(frozen=True)
class Condition:
    name: str
    recordings: tuple[Recording, ...]
    images: tuple[LabelledImage, ...]


def read_labels(path: Path) -> Turns:
    """The speech segments of a labels file (RTTM, or ``start end`` a line); a bad line is named."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the labels: {exc}") from None
    if path.suffix == ".rttm":
        return rttm_turns(text, str(path))
    turns = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.partition("#")[0].split()
        if not fields:
            continue
        try:
            start, end = float(fields[0]), float(fields[1])
        except (IndexError, ValueError):
            raise ValueError(f"{path}:{number}: expected 'start end' in seconds, not {line.strip()!r}") from None
        if not 0.0 <= start <= end:
            raise ValueError(f"{path}:{number}: a segment needs 0 <= start <= end, not {start:g} {end:g}")
        turns.append((start, end))
    return turns


def _condition(folder: Path, name: str, skip: tuple[str, ...] = ()) -> Condition:
    recordings = []
    for wav in sorted(folder.glob("*.wav")):
        labels = [wav.with_suffix(suffix) for suffix in LABEL_SUFFIXES if wav.with_suffix(suffix).is_file()]
        if len(labels) != 1:
            found = "none" if not labels else " and ".join(p.name for p in labels)
            raise ValueError(f"{wav}: needs one labels file, {wav.stem}.rttm or {wav.stem}.txt (found {found})")
        recordings.append(Recording(wav, read_labels(labels[0])))
    loose = sorted(
        p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and p.name not in skip
    )
    if loose:
        raise ValueError(
            f"{folder / loose[0]}: a photograph goes in a folder named by its label (happy/, no_face/, ...)"
        )
    images = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if sub.name not in LABELS:
            raise ValueError(
                f"{sub}: a folder in a condition is named by its photographs' label: one of {', '.join(LABELS)}"
            )
        for image in sorted(p for p in sub.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
            images.append(LabelledImage(image, Emotion(sub.name)))
    return Condition(name, tuple(recordings), tuple(images))


def find_conditions(root: str | os.PathLike[str]) -> list[Condition]:
    """The conditions under ``root`` (layout in the module's docstring); a folder without any is an error."""
    folder = Path(root)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    conditions = []
    if (
        any(folder.glob("*.wav"))
        or any((folder / label).is_dir() for label in LABELS)
        or any(p.suffix.lower() in IMAGE_SUFFIXES and p.name != PLOT for p in folder.iterdir())
    ):
        conditions.append(_condition(folder, folder.resolve().name, skip=(PLOT,)))
    for sub in sorted(
        p for p in folder.iterdir() if p.is_dir() and p.name not in LABELS and not p.name.startswith(".")
    ):
        conditions.append(_condition(sub, sub.name))
    conditions = [c for c in conditions if c.recordings or c.images]
    if not conditions:
        raise ValueError(
            f"{folder}: no labelled recording (NAME.wav with NAME.rttm or NAME.txt) or photograph "
            f"(in a folder named by its label) in it or in a condition's folder in it"
        )
    return conditions


def labelled_mask(turns: Turns, length: int, rate: int) -> np.ndarray:
    """For each of ``length`` samples at ``rate``, whether a labelled segment covers it."""
    mask = np.zeros(length, dtype=bool)
    for start, end in turns:
        mask[int(round(start * rate)) : int(round(end * rate))] = True
    return mask


class LabelledSpeech:
    """The labels heard as a voice detector hears sound: fed the labels' mask as samples (1: speech),
    one verdict a sample, so ``TalkMeter`` counts the labels' talk exactly as it counts a detector's."""

    frame_length = 1

    def voiced(self, samples: np.ndarray) -> np.ndarray:
        verdicts: np.ndarray = np.asarray(samples) != 0
        return verdicts

    def reset(self) -> None:
        pass

    def describe(self) -> str:
        return "the labels"


@dataclass(frozen=True)
class Settings:
    calibration_seconds: float = 2.0
    vad_threshold: float = 0.5
    threshold_factor: float = 4.0


@dataclass
class TalkResult:
    """One detector over a condition's recordings: seconds of agreement, and the trials' scores."""

    detector: str
    description: str = ""
    true_positive: float = 0.0  # seconds labelled speech and heard as speech
    false_positive: float = 0.0  # heard as speech, not labelled
    false_negative: float = 0.0  # labelled, not heard
    confusion: np.ndarray = field(default_factory=lambda: np.zeros((3, 3), dtype=np.int64))  # [labels][heard]

    @property
    def precision(self) -> float | None:
        heard = self.true_positive + self.false_positive
        return self.true_positive / heard if heard else None

    @property
    def recall(self) -> float | None:
        labelled = self.true_positive + self.false_negative
        return self.true_positive / labelled if labelled else None

    @property
    def f1(self) -> float | None:
        both = 2 * self.true_positive + self.false_positive + self.false_negative
        return 2 * self.true_positive / both if both else None

    @property
    def trials(self) -> int:
        return int(self.confusion.sum())

    @property
    def right(self) -> int:
        return int(np.trace(self.confusion))


@dataclass
class FaceResult:
    """One face detector (with the light emotion model) over a condition's photographs."""

    detector: str
    description: str = ""
    confusion: np.ndarray = field(default_factory=lambda: np.zeros((len(LABELS), len(LABELS)), dtype=np.int64))

    def _rows(self, with_face: bool) -> np.ndarray:
        no_face = LABELS.index(Emotion.NO_FACE.value)
        rows = [i for i in range(len(LABELS)) if (i != no_face) == with_face]
        found: np.ndarray = self.confusion[rows]
        return found

    @property
    def with_face(self) -> int:
        return int(self._rows(True).sum())

    @property
    def found(self) -> int:
        """Photographs with a face on which a face was found (whatever emotion it was read as)."""
        no_face = LABELS.index(Emotion.NO_FACE.value)
        rows = self._rows(True)
        return int(rows.sum() - rows[:, no_face].sum())

    @property
    def without_face(self) -> int:
        return int(self._rows(False).sum())

    @property
    def false_faces(self) -> int:
        """Photographs without a face on which one was found."""
        no_face = LABELS.index(Emotion.NO_FACE.value)
        rows = self._rows(False)
        return int(rows.sum() - rows[:, no_face].sum())

    @property
    def detection_rate(self) -> float | None:
        return self.found / self.with_face if self.with_face else None

    @property
    def emotion_right(self) -> int:
        """Photographs with a face read as their label's emotion."""
        no_face = LABELS.index(Emotion.NO_FACE.value)
        return int(sum(self.confusion[i, i] for i in range(len(LABELS)) if i != no_face))


@dataclass
class ConditionResult:
    name: str
    recordings: int
    seconds: float  # of recordings measured (after each one's calibration)
    images: int
    talk: dict[str, TalkResult]
    faces: dict[str, FaceResult]


def evaluate_recording(
    recording: Recording, result: TalkResult, settings: Settings, silero: Callable[[], VoiceDetector]
) -> float:
    """Adds one recording to ``result`` (its detector's); returns the seconds measured."""
    samples, rate = read_wav_mono(recording.path)
    if result.detector == "silero" and rate != VAD_RATE:
        samples, rate = resample(samples, rate, VAD_RATE), VAD_RATE  # as the WAV back-end hears it
    rule = TalkRule(sample_rate=rate, threshold_factor=settings.threshold_factor)
    calibration = int(round(settings.calibration_seconds * rate))
    if calibration >= len(samples):
        raise ValueError(
            f"{recording.path}: lasts {len(samples) / rate:.2f} s, not more than the calibration's "
            f"{settings.calibration_seconds:g} s (the room with nobody talking, before the labelled part)"
        )
    if result.detector == "silero":
        detector = silero()
    else:
        detector = open_detector(result.detector, rule, settings.vad_threshold, lambda: samples[:calibration])
    result.description = detector.describe()
    heard, truth = samples[calibration:], labelled_mask(recording.turns, len(samples), rate)[calibration:]
    detector.reset()
    found = np.repeat(detector.voiced(heard), detector.frame_length)
    labelled = truth[: len(found)]
    result.true_positive += np.count_nonzero(found & labelled) / rate
    result.false_positive += np.count_nonzero(found & ~labelled) / rate
    result.false_negative += np.count_nonzero(~found & labelled) / rate
    labels = LabelledSpeech()
    spoken = truth.astype(np.int16)
    for start in range(0, len(heard) - rule.window_length + 1, rule.window_length):
        expected = talk_score(measure_talk(spoken[start:], labels, rule))
        measured = talk_score(measure_talk(heard[start:], detector, rule))
        result.confusion[expected, measured] += 1
    return len(heard) / rate


def evaluate_faces(images: tuple[LabelledImage, ...], result: FaceResult, model: Any) -> None:
    """Adds each photograph's emotion as ``model`` (a loaded LightEmotionModel) reads it to ``result``."""
    import cv2

    for image in images:
        frame = cv2.imread(str(image.path), cv2.IMREAD_COLOR)
        if frame is None:
            raise ValueError(f"{image.path}: cannot be read as an image")
        read = model.analyze(frame)
        result.confusion[LABELS.index(image.label.value), LABELS.index(Emotion(read).value)] += 1


def evaluate(conditions: list[Condition], settings: Settings | None = None) -> list[ConditionResult]:
    """Every condition with every talk detector and every face detector (each model loaded once)."""
    settings = settings or Settings()
    silero: list[VoiceDetector] = []

    def shared_silero() -> VoiceDetector:
        if not silero:  # one model for every recording: TalkMeter resets it for each trial
            rule = TalkRule(sample_rate=VAD_RATE)
            silero.append(open_detector("silero", rule, settings.vad_threshold, lambda: np.zeros(0, np.int16)))
        return silero[0]

    models: dict[str, Any] = {}
    results = []
    for condition in conditions:
        talk = {name: TalkResult(name) for name in DETECTORS} if condition.recordings else {}
        seconds = 0.0
        for recording in condition.recordings:
            # each detector measures the same part of the recording: its seconds are counted once
            seconds += [evaluate_recording(recording, result, settings, shared_silero) for result in talk.values()][0]
        faces = {}
        if condition.images:
            for name in FACE_DETECTORS:
                if name not in models:
                    from services.vision.backends.light import LightEmotionModel

                    models[name] = LightEmotionModel(face_detector=name)
                    models[name].load()
                faces[name] = FaceResult(name, models[name].describe())
                evaluate_faces(condition.images, faces[name], models[name])
        results.append(
            ConditionResult(condition.name, len(condition.recordings), seconds, len(condition.images), talk, faces)
        )
    return results


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


def as_json(results: list[ConditionResult], settings: Settings) -> dict[str, Any]:
    """The results as plain data (``--json``): rates, counts and both confusion tables per condition."""
    conditions = {}
    for result in results:
        conditions[result.name] = {
            "recordings": result.recordings,
            "seconds": round(result.seconds, 3),
            "images": result.images,
            "talk": {
                name: {
                    "detector": talk.description,
                    "precision": _rounded(talk.precision),
                    "recall": _rounded(talk.recall),
                    "f1": _rounded(talk.f1),
                    "trials": talk.trials,
                    "score_right": talk.right,
                    "score_confusion": {
                        "rows": "the labels' talk score",
                        "columns": "the heard talk score",
                        "scores": list(TALK_SCORES),
                        "counts": talk.confusion.tolist(),
                    },
                }
                for name, talk in result.talk.items()
            },
            "faces": {
                name: {
                    "detector": faces.description,
                    "with_face": faces.with_face,
                    "found": faces.found,
                    "detection_rate": _rounded(faces.detection_rate),
                    "without_face": faces.without_face,
                    "false_faces": faces.false_faces,
                    "emotion_right": faces.emotion_right,
                    "emotion_confusion": {
                        "rows": "the photographs' label",
                        "columns": "the emotion read",
                        "labels": list(LABELS),
                        "counts": faces.confusion.tolist(),
                    },
                }
                for name, faces in result.faces.items()
            },
        }
    return {
        "settings": {
            "calibration_seconds": settings.calibration_seconds,
            "vad_threshold": settings.vad_threshold,
            "threshold_factor": settings.threshold_factor,
        },
        "conditions": conditions,
    }


def _rate(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _fraction(part: int, whole: int) -> str:
    return f"{part}/{whole}" if whole else "-"


def table(results: list[ConditionResult]) -> str:
    """The results as text: a block per condition, a line per detector, and both confusion tables."""
    lines = []
    for result in results:
        lines.append(
            f"{result.name}: {result.recordings} recording(s), {result.seconds:.1f} s measured; {result.images} photograph(s)"
        )
        if result.talk:
            lines.append(
                "  talk      precision  recall  F1     talk score right   trials by score: labels -> heard 0/+1/+2"
            )
            for name, talk in result.talk.items():
                rows = "  ".join(f"{score}: {' '.join(str(n) for n in talk.confusion[score])}" for score in TALK_SCORES)
                lines.append(
                    f"  {name:<9} {_rate(talk.precision):<10} {_rate(talk.recall):<7} {_rate(talk.f1):<6} "
                    f"{_fraction(talk.right, talk.trials):<18} {rows}"
                )
        if result.faces:
            lines.append("  faces     found      false faces  emotion right")
            for name, faces in result.faces.items():
                lines.append(
                    f"  {name:<9} {_fraction(faces.found, faces.with_face):<10} "
                    f"{_fraction(faces.false_faces, faces.without_face):<12} "
                    f"{_fraction(faces.emotion_right, faces.with_face)}"
                )
            shown = [i for i in range(len(LABELS)) if any(f.confusion[i].sum() for f in result.faces.values())]
            header = " ".join(f"{label[:7]:>7}" for label in LABELS)
            for name, faces in result.faces.items():
                lines.append(f"  emotion read with {name} (rows: label; columns: read)")
                lines.append(f"    {'':<9}{header}")
                for i in shown:
                    lines.append(f"    {LABELS[i][:8]:<9}" + " ".join(f"{n:>7}" for n in faces.confusion[i]))
    return "\n".join(lines)


def figure(results: list[ConditionResult], path: str | os.PathLike[str] | None = None, dpi: int = 90) -> Figure:
    """Per condition, bars of each talk detector's F1 and share of talk scores right, and each face
    detector's detection rate and share of faceless photographs given a face; written private."""
    from matplotlib.figure import Figure

    names = [result.name for result in results]
    panels: list[tuple[str, tuple[str, ...], Callable[[ConditionResult, str], float | None]]] = [
        ("talk detection F1", DETECTORS, lambda r, d: r.talk[d].f1 if d in r.talk else None),
        (
            "talk score right (share of trials)",
            DETECTORS,
            lambda r, d: r.talk[d].right / r.talk[d].trials if d in r.talk and r.talk[d].trials else None,
        ),
        (
            "faces found (share with a face)",
            FACE_DETECTORS,
            lambda r, d: r.faces[d].detection_rate if d in r.faces else None,
        ),
        (
            "false faces (share without a face)",
            FACE_DETECTORS,
            lambda r, d: (
                r.faces[d].false_faces / r.faces[d].without_face if d in r.faces and r.faces[d].without_face else None
            ),
        ),
    ]
    figure = Figure(figsize=(max(6.0, 1.2 * len(names) + 3.0), 7.0), layout="constrained")
    axes = figure.subplots(2, 2, squeeze=False, sharex=True).ravel()
    x = np.arange(len(names))
    for ax, (title, detectors, value) in zip(axes, panels):
        width = 0.8 / len(detectors)
        for index, detector in enumerate(detectors):
            heights = [value(result, detector) for result in results]
            ax.bar(
                x + (index - (len(detectors) - 1) / 2) * width,
                [np.nan if h is None else h for h in heights],
                width,
                label=detector,
            )
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", linewidth=0.3)
        ax.legend(fontsize=7, frameon=False)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    figure.suptitle("manami perception eval: per condition (an empty bar: nothing of that kind in it)", fontsize=9)
    if path is not None:
        image = io.BytesIO()
        figure.savefig(image, dpi=dpi, format="png")
        write_private(path, image.getvalue())
    return figure
