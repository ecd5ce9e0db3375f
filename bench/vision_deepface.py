"""DeepFace back-end: the first analysis after start against a warm one.

Target: the first analysis after the back-end has started is no slower than 1.5 x a warm one.
Method: each case runs in a fresh process (nothing cached). "manami" starts the camera
back-end (OpenCV capture over an image sequence of scikit-image's astronaut photograph; start
builds the model and analyses one frame), then times step 1 and 20 more (frame read included); "plain DeepFace" calls DeepFace.analyze with no
warm-up, for contrast. The weights are the stand-in of services.vision.standin: DeepFace's layers
and shapes with random weights (the real file cannot be downloaded here), so the cost is the real
model's but the answers are not.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.common import run_child

RATIO_TARGET = 1.5
WARM_RUNS = 20


def _child(home: str, mode: str) -> None:
    import cv2
    from skimage import data

    os.environ["DEEPFACE_HOME"] = home
    os.environ["DEEPFACE_BACKEND_ENGINE"] = "onnx"
    frame = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    start = time.perf_counter()
    if mode == "manami":
        from services.vision.backends.hardware import CameraEmotionSensor, CameraOptions

        # the camera code path: OpenCV's VideoCapture over an image sequence (frame 0 warms up)
        frames = Path(home) / "frames"
        frames.mkdir(exist_ok=True)
        for i in range(2 + WARM_RUNS):
            cv2.imwrite(str(frames / f"{i:03d}.png"), frame if i % 2 else cv2.flip(frame, 1))
        camera = CameraEmotionSensor(
            CameraOptions(device=str(frames / "%03d.png"), flush_frames=0, model="deepface", deepface_home=home)
        ).__enter__()
        step = iter(range(10**6))

        def analyze(_image):  # type: ignore[no-untyped-def]
            return camera.emotion(next(step), timeout=60.0)
    else:
        from deepface import DeepFace

        def analyze(image):  # type: ignore[no-untyped-def]
            return DeepFace.analyze(image, actions=("emotion",), detector_backend="opencv", silent=True)

    started = time.perf_counter() - start
    times = []
    for _ in range(1 + WARM_RUNS):
        begin = time.perf_counter()
        analyze(frame)
        times.append(time.perf_counter() - begin)
    print(json.dumps({"start": started, "first": times[0], "warm": times[1:]}))


def _run(home: str, mode: str) -> dict:
    return run_child("bench.vision_deepface", "--child", home, mode)


def main(argv: list[str] | None = None) -> int:
    from bench.common import machine_line
    from services.vision.backends.deepface_model import weights_path
    from services.vision.standin import write_standin_emotion_onnx

    print(machine_line("deepface", "onnxruntime", "opencv-contrib-python-headless", "numpy"))
    print(
        "method: fresh process per case; 1 + 20 analyses of a 512x512 photograph with one face; "
        "weights: same-architecture stand-in (random weights)"
    )
    verdict = 0
    with tempfile.TemporaryDirectory() as home:
        write_standin_emotion_onnx(weights_path(home))
        for mode in ("manami", "plain"):
            figures = _run(home, mode)
            warm = statistics.median(figures["warm"])
            ratio = figures["first"] / warm
            label = "manami (warmed at start)" if mode == "manami" else "plain DeepFace (no warm-up)"
            line = (
                f"{label}: start {figures['start'] * 1000:.0f} ms, first analysis {figures['first'] * 1000:.1f} ms, "
                f"warm median {warm * 1000:.1f} ms, first/warm {ratio:.2f}"
            )
            if mode == "manami":
                met = ratio <= RATIO_TARGET
                verdict = 0 if met else 1
                line += f"; target <= {RATIO_TARGET}: {'met' if met else 'MISSED'}"
            print(line)
    return verdict


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(main())
