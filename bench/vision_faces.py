"""Face finding (YuNet, Haar, BlazeFace) plus the light emotion model: ms per frame at 640x480 and 320x240, faces found.

Target: face plus emotion in at most 25 ms per 640 x 480 frame on this CPU, with the default detector.
Method: the light model's ``analyze`` (face finding, the crop, fer's model on LiteRT) on the
astronaut portrait framed by services/vision/camera_conditions.py (the face 1/4 of the frame wide)
at 640 x 480 and 320 x 240; 10 warm-up runs, then 100; OpenCV's default threads and one thread;
wall time (the target's) and CPU time of all threads.
BlazeFace full-range on LiteRT (bench/_blazeface.py; measured beside the two, not a back-end of the
service: it finds no face that fills the frame) takes the light model's detector's place, when its
model is installed (the face-models group).
Then every camera condition of that module (two real portraits, five photographs without a
face): found / total per detector and condition. Then the vision back-end's memory: a fresh
process imports the vision service and enters the image-file back-end with the light model and
each detector (models loaded, one frame analysed), and reads its peak resident set (VmHWM).
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.common import run_child

TARGET_MS = 25.0
DETECTORS = ("yunet", "haar")
RUNS = 100


def _memory_child(detector: str, image: str) -> None:
    import services.vision.__main__  # noqa: F401  (what the service process imports)
    from services.vision.backends.imagefile import ImageFileEmotionSensor, ImageOptions

    with ImageFileEmotionSensor(ImageOptions(path=image, model="light", face_detector=detector)) as sensor:
        emotion = sensor.emotion(1, timeout=30.0)
        status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    print(json.dumps({"emotion": str(emotion), "hwm_kb": int(status["VmHWM"].split()[0])}))


def _memory(detector: str, image: str) -> dict:
    return run_child("bench.vision_faces", "--memory", detector, image)


def _ms_per_frame(analyze, frame) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    """Median and p95 wall ms, and median CPU ms (all threads: what a loaded machine cannot inflate)."""
    for _ in range(10):
        analyze(frame)
    times, cpu = [], []
    for _ in range(RUNS):
        start, start_cpu = time.perf_counter(), time.process_time()
        analyze(frame)
        times.append((time.perf_counter() - start) * 1000)
        cpu.append((time.process_time() - start_cpu) * 1000)
    times.sort()
    return statistics.median(times), times[int(0.95 * len(times))], statistics.median(cpu)


def main(argv: list[str] | None = None) -> int:
    import cv2

    from bench._blazeface import BlazeFaceDetector
    from bench.common import machine_line
    from services.common.model_files import ModelMissing
    from services.vision.backends.light import LightEmotionModel
    from services.vision.camera_conditions import PORTRAIT_FACES, box_holds, camera_frames, framed, photograph

    print(machine_line("opencv-contrib-python-headless", "ai-edge-litert", "numpy"))
    photo = photograph("astronaut")
    frames = {
        "640x480": framed(photo, PORTRAIT_FACES["astronaut"], 0.25)[0],
        "320x240": framed(photo, PORTRAIT_FACES["astronaut"], 0.25, size=(320, 240))[0],
    }
    models = {name: LightEmotionModel(face_detector=name) for name in DETECTORS}
    for model in models.values():
        model.load()
    try:
        blazeface = BlazeFaceDetector()
    except ModelMissing as missing:
        print(f"BlazeFace left out: {missing}")
    else:
        models["blazeface"] = LightEmotionModel()
        models["blazeface"].load()
        models["blazeface"].detector = blazeface  # the same model, another face finder
    default_threads = cv2.getNumThreads()
    print(f"method: face + emotion (LightEmotionModel.analyze), {RUNS} runs after 10 warm-up, the light model 1 thread")
    verdict = 0
    for threads in (default_threads, 1):
        cv2.setNumThreads(threads)
        for name, model in models.items():
            for size, frame in frames.items():
                median, p95, cpu = _ms_per_frame(model.analyze, frame)
                answer = model.analyze(frame)
                line = (
                    f"{name:9} {size} OpenCV threads {threads}: median {median:.1f} ms, p95 {p95:.1f} ms, "
                    f"CPU {cpu:.1f} ms ({answer})"
                )
                if name == "yunet" and size == "640x480" and threads == default_threads:
                    met = p95 <= TARGET_MS
                    verdict = 0 if met else 1
                    line += f"; target <= {TARGET_MS} ms: {'met' if met else 'MISSED'}"
                print(line)
    cv2.setNumThreads(default_threads)

    print("found / total per condition (a face found: the largest box holds its centre; no face: none found):")
    cases = camera_frames()
    conditions = list(dict.fromkeys(case.condition for case in cases))
    tally = {name: dict.fromkeys(conditions, (0, 0)) for name in models}
    for name, model in models.items():
        for case in cases:
            box = model.detector.largest(case.image)
            right = box is None if case.face_centre is None else box_holds(box, case.face_centre)
            found, total = tally[name][case.condition]
            tally[name][case.condition] = (found + right, total + 1)
    print(f"  {'condition':12}" + "".join(f"{name:>10}" for name in models))
    for condition in conditions:
        cells = "".join(f"{f'{tally[name][condition][0]}/{tally[name][condition][1]}':>10}" for name in models)
        print(f"  {condition:12}{cells}")
    for name in models:
        faces = [tally[name][c] for c in conditions if c != "no face"]
        print(
            f"  {name}: faces found {sum(f for f, _ in faces)}/{sum(t for _, t in faces)}, "
            f"photographs without a face left without one {tally[name]['no face'][0]}/{tally[name]['no face'][1]}"
        )

    with tempfile.TemporaryDirectory() as folder:
        image = str(Path(folder) / "astronaut.png")
        cv2.imwrite(image, frames["640x480"])
        for name in DETECTORS:
            memory = _memory(name, image)
            print(
                f"vision back-end with the light model and {name}, loaded, one frame read ({memory['emotion']}): "
                f"peak resident {memory['hwm_kb'] / 1024:.0f} MiB"
            )
    return verdict


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--memory":
        _memory_child(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(main())
