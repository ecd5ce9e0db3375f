"""Light emotion model (fer's quantized model on LiteRT): time per face, face detection excluded.

Target: at most 10 ms per face on this machine. Method: scikit-image's astronaut photograph; the
face is found once; then ``classify_face`` (crop resize to 64 x 64, scaling, LiteRT invoke, read
out) runs 500 times after 20 warm-up runs; one thread, as on the robot. Detection is timed apart.
"""

from __future__ import annotations

import statistics
import time

TARGET_MS = 10.0


def main(argv: list[str] | None = None) -> int:
    import cv2
    from skimage import data

    from bench.common import machine_line
    from services.vision.backends.light import LightEmotionModel

    print(machine_line("ai-edge-litert", "opencv-contrib-python-headless", "numpy"))
    model = LightEmotionModel(threads=1)
    model.load()
    gray = cv2.cvtColor(data.astronaut()[:, :, ::-1].copy(), cv2.COLOR_BGR2GRAY)
    detect = []
    for _ in range(10):
        start = time.perf_counter()
        box = model.detector.largest(gray)
        detect.append(time.perf_counter() - start)
    assert box is not None, "no face in the astronaut photograph"
    face = model.face_input(gray, box)
    for _ in range(20):
        model.classify_face(face)
    times = []
    for _ in range(500):
        start = time.perf_counter()
        emotion, _ = model.classify_face(face)
        times.append(time.perf_counter() - start)
    times_ms = sorted(t * 1000 for t in times)
    median, p95 = statistics.median(times_ms), times_ms[int(0.95 * len(times_ms))]
    print(f"method: classify_face on a {face.shape[1]}x{face.shape[0]} face crop, 500 runs after 20 warm-up, 1 thread")
    print(
        f"light model per face: median {median:.3f} ms, p95 {p95:.3f} ms, max {times_ms[-1]:.3f} ms "
        f"(answer: {emotion}); target <= {TARGET_MS} ms: {'met' if p95 <= TARGET_MS else 'MISSED'}"
    )
    print(
        f"face detection ({model.detector.name}, 512x512 grey, not in the figure above): "
        f"median {statistics.median(detect) * 1000:.1f} ms (face and emotion per frame: bench.vision_faces)"
    )
    return 0 if p95 <= TARGET_MS else 1


if __name__ == "__main__":
    raise SystemExit(main())
