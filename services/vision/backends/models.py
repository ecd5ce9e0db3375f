"""Choosing the emotion model, and running it off the caller's thread with a deadline.

``model = "auto"`` (the default) picks DeepFace when its weights are present (and the pinned file)
and deepface is installed, else the light model, and says which it chose and why.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import importlib.util
import logging
import queue
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from protocol.messages import Emotion
from services.common.model_files import ModelFile, ModelMissing
from services.common.options import BackendOptions, Count, NotNegative, one_of
from services.vision.backends import deepface_model
from services.vision.backends.deepface_model import DeepFaceEmotionModel, weights_path
from services.vision.backends.light import LightEmotionModel
from services.vision.faces import FACE_DETECTORS

log = logging.getLogger(__name__)

MODEL_CHOICES = ("auto", "deepface", "light")
STOP_TIMEOUT = 5.0  # seconds an analysis under way gets to finish when the sensor closes


class EmotionModel(Protocol):
    name: str

    def describe(self) -> str: ...

    def load(self) -> None: ...

    def analyze(self, frame_bgr: np.ndarray) -> Emotion: ...

    def probabilities(self, frame_bgr: np.ndarray) -> dict[Emotion, float] | None: ...


def combined_emotion(readings: list[dict[Emotion, float] | None]) -> Emotion:
    """The emotion of several frames: the largest mean probability over the frames that show a face
    (a frame without one does not vote: a child turning away for a moment is still there);
    ``no_face`` when none does. A tie goes to the emotion first in ``protocol.messages.Emotion``."""
    faces = [reading for reading in readings if reading is not None]
    if not faces:
        return Emotion.NO_FACE
    emotions = [emotion for emotion in Emotion if emotion is not Emotion.NO_FACE]
    means = [sum(reading.get(emotion, 0.0) for reading in faces) / len(faces) for emotion in emotions]
    return emotions[int(np.argmax(means))]


def choose_model(
    model: str = "auto",
    *,
    detector: str = "opencv",
    deepface_home: str | None = None,
    light_model_path: str | None = None,
    threads: int = 1,
    face_detector: str = "yunet",
    deepface_pin: ModelFile = deepface_model.WEIGHTS,
) -> tuple[EmotionModel, str]:
    """The model and a sentence saying why it was chosen (``deepface_pin``: DeepFace's weights' pin)."""
    one_of("vision", "model", model, MODEL_CHOICES)
    if model == "deepface":
        return DeepFaceEmotionModel(detector, deepface_home, deepface_pin), 'model = "deepface" in the config'
    if model == "light":
        light = LightEmotionModel(light_model_path, threads, face_detector=face_detector)
        return light, 'model = "light" in the config'
    weights = weights_path(deepface_home)
    if not weights.is_file():
        reason = f"auto: DeepFace's weights are not at {weights} (`manami vision fetch-weights` gets them)"
    elif importlib.util.find_spec("deepface") is None:
        reason = "auto: deepface is not installed (pip install 'manami[robot]')"
    else:
        try:
            deepface_pin.verified(weights)
        except ModelMissing as altered:
            reason = f"auto: {altered}"
        else:
            return DeepFaceEmotionModel(
                detector, deepface_home, deepface_pin
            ), f"auto: DeepFace's weights are at {weights}"
    return LightEmotionModel(light_model_path, threads, face_detector=face_detector), reason


class _AnalysisWorker:
    """One daemon thread running tasks in order: a camera read that never returns cannot keep the
    process from stopping (a ThreadPoolExecutor's thread would be joined at exit)."""

    def __init__(self) -> None:
        self._tasks: queue.SimpleQueue[tuple[concurrent.futures.Future[Any], Callable[[], object]] | None] = (
            queue.SimpleQueue()
        )
        self._thread = threading.Thread(target=self._run, name="vision-analysis", daemon=True)
        self._thread.start()

    def submit(self, task: Callable[[], object]) -> concurrent.futures.Future[Any]:
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        self._tasks.put((future, task))
        return future

    def _run(self) -> None:
        while (item := self._tasks.get()) is not None:
            future, task = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(task())
            except BaseException as exc:  # handed to the caller of future.result()
                future.set_exception(exc)

    def stop(self, timeout: float) -> bool:
        """Let the running task finish (at most ``timeout`` s); False if it is still running."""
        self._tasks.put(None)
        self._thread.join(timeout)
        return not self._thread.is_alive()


class ModelOptions(BackendOptions, frozen=True):
    """The emotion model's options, which every frame back-end of vision takes (``[vision.options]``)."""

    #: "auto" (DeepFace when its weights are present, else light), "deepface" or "light"
    model: str = "auto"
    #: DeepFace's face detector
    detector: str = "opencv"
    #: where DeepFace's .deepface/weights/ is; None: $DEEPFACE_HOME or home
    deepface_home: str | None = None
    #: the light model's .tflite; None: fer's, shipped with manami
    light_model_path: str | None = None
    #: threads of the light model
    threads: Count = 1
    #: the light model's face finder: "yunet" or "haar" (services/vision/faces.py)
    face_detector: str = "yunet"
    #: frames read per step, their emotion combined (mean probability)
    frames: Count = 1
    #: seconds between them
    frame_gap: NotNegative = 0.1


class FrameEmotionSensor:
    """An EmotionSensor made of a frame source and an emotion model (the model loads on enter).

    Subclasses give ``_open``, ``_frame`` (a BGR image taken now, or ``None``) and ``_close``;
    entering loads the model and analyses one frame from the source, so the first step is warm.
    Frame taking and analysis run on one worker thread, so a slow model or a stuck camera costs a
    step at most its timeout; while an analysis is still running no other is queued behind it.
    Options ``frames`` (1) and ``frame_gap`` (s, 0.1): a step reads that many frames that far
    apart and gives their combined emotion (``combined_emotion``); one frame gives its own.
    """

    owner = "vision"

    def __init__(self, options: ModelOptions) -> None:
        one_of(self.owner, "face_detector", options.face_detector, FACE_DETECTORS)  # also when DeepFace is chosen
        self.frames = options.frames
        self.frame_gap = options.frame_gap
        self.model, self.model_reason = choose_model(
            options.model,
            detector=options.detector,
            deepface_home=options.deepface_home,
            light_model_path=options.light_model_path,
            threads=options.threads,
            face_detector=options.face_detector,
        )
        self._worker: _AnalysisWorker | None = None
        self._pending: concurrent.futures.Future[Any] | None = None
        self._cancelled: concurrent.futures.Future[Any] = concurrent.futures.Future()  # done once cancelled

    def cancel(self) -> None:
        """End the wait for an analysis now (from any thread): the service is stopping."""
        with contextlib.suppress(concurrent.futures.InvalidStateError):
            self._cancelled.set_result(None)

    def _result(self, future: concurrent.futures.Future[Any], deadline: float) -> Emotion | None:
        """``future``'s result by ``deadline`` (else TimeoutError); ``None`` at once when cancelled."""
        done, _ = concurrent.futures.wait(
            [future, self._cancelled],
            max(0.0, deadline - time.monotonic()),
            return_when=concurrent.futures.FIRST_COMPLETED,
        )
        if future in done:
            emotion: Emotion | None = future.result()
            return emotion
        if self._cancelled in done:
            return None
        raise concurrent.futures.TimeoutError

    def describe(self) -> str:
        """The emotion model (and its face finder, its files' hashes) this back-end reads faces with."""
        return f"the {self.model.describe()}; {self.model_reason}"

    def _open(self) -> None: ...

    def _close(self) -> None: ...

    def _frame(self) -> np.ndarray | None:
        raise NotImplementedError

    def _warm_frame(self) -> np.ndarray | None:
        return self._frame()

    def __enter__(self) -> FrameEmotionSensor:
        log.info("%s: using the %s; %s", self.owner, self.model.describe(), self.model_reason)
        self.model.load()
        self._open()
        try:
            # one analysis of a real frame: face finding allocates for the frame size on first use
            warm = self._warm_frame()
            if warm is not None:
                self.model.analyze(warm)
        except BaseException:
            self._close()
            raise
        self._worker = _AnalysisWorker()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if self._worker is not None:
            if self._cancelled.done() and not self._worker.stop(timeout=0.1):
                # the service is stopping: not waited for; the process's end frees the camera
                log.info("%s: stopping with an analysis still running", self.owner)
                self._worker = None
                return
            if not self._worker.stop(timeout=STOP_TIMEOUT):
                log.warning(
                    "%s: an analysis still runs after %.0f s; closing the source under it", self.owner, STOP_TIMEOUT
                )
            self._worker = None
        self._close()

    def _take_and_analyze(self, step: int) -> Emotion | None:
        if self.frames == 1:
            frame = self._frame()
            if frame is None:
                log.warning("%s: step %d: no frame", self.owner, step)
                return None
            return self.model.analyze(frame)
        # several frames frame_gap apart, their probabilities combined (combined_emotion)
        readings: list[dict[Emotion, float] | None] = []
        for taken in range(self.frames):
            if taken and self._cancelled_within(self.frame_gap):
                return None
            frame = self._frame()
            if frame is None:
                break  # the source ran out: what was read so far counts
            readings.append(self.model.probabilities(frame))
        if not readings:
            log.warning("%s: step %d: no frame", self.owner, step)
            return None
        return combined_emotion(readings)

    def _cancelled_within(self, seconds: float) -> bool:
        done, _ = concurrent.futures.wait([self._cancelled], seconds)
        return bool(done)

    def emotion(self, step: int, timeout: float) -> Emotion | None:
        if self._worker is None:
            raise RuntimeError(f"{self.owner}: not open (use the back-end as a context manager)")
        deadline = time.monotonic() + timeout
        if self._pending is not None and not self._pending.done():
            # an earlier step's analysis still runs (stuck camera, slow model): wait for it, never
            # pile up more; its answer belongs to an old frame and is not used
            try:
                self._result(self._pending, deadline)
            except concurrent.futures.TimeoutError:
                log.warning("%s: step %d: an earlier analysis is still running", self.owner, step)
                return None
            except Exception:  # that step already gave up on it
                pass
        future = self._worker.submit(lambda: self._take_and_analyze(step))
        self._pending = future
        try:
            return self._result(future, deadline)
        except concurrent.futures.TimeoutError:
            log.warning("%s: step %d: no emotion within %.2f s", self.owner, step, timeout)
            return None
