"""The browser body: frame -> emotion reading, step settled -> console showing it, the web service's
CPU and memory.

Targets: a frame leaving the avatar page to the emotion reading on the bus, median <= 100 ms with
the light model; a step settled to the console showing it, median <= 100 ms.

Method: the robot of ``manami up --body browser`` (router, the five services with browser back-ends,
web, learner; the Launcher, as manami up starts them) on loopback, and Debian's headless Chromium
(Playwright) on the avatar page and the console, its camera a y4m of scikit-image's astronaut at 5
frames a second (320 x 240 JPEG, quality 0.7 on the bus), its microphone a real conversation (WAV). For
every step the bench's own Zenoh session hears the emotion SenseRequest, the first camera frame
after it (stamped by the page's clock just before it is encoded), and the reading: the figure is
the reading's arrival minus that stamp (one machine, one clock). The console records when it showed
each step (``Date.now()``); the figure is that minus the record's ``time`` (the learner's clock at
settling). The web service's CPU is its utime + stime over the run from /proc, per second of wall
time; its memory the resident set at the end.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

TARGET_MS = 100.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.web", description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8)
    args = parser.parse_args(argv)

    import zenoh
    from playwright.sync_api import sync_playwright

    from bench.common import cpu_seconds, machine_line
    from protocol import keys
    from protocol.bus import BusSettings, open_session
    from protocol.codec import decode_checked
    from protocol.messages import CameraFrame, EmotionReading, SenseRequest
    from services.up.command import browser_body
    from services.up.launcher import Launcher
    from services.up.processes import free_port
    from services.web.core import new_token
    from services.audio.speech_sample import conversation_wav
    from services.web.fake_media import astronaut_frame, chromium_with_fake_media, write_y4m

    print(machine_line("starlette", "uvicorn", "websockets", "playwright", "eclipse-zenoh", "ai-edge-litert"))
    with tempfile.TemporaryDirectory(prefix="manami-bench-web-") as folder:
        work = Path(folder)
        video, audio = write_y4m(work / "astronaut.y4m", astronaut_frame()), work / "conversation.wav"
        conversation_wav(audio)
        web_port, bus_port = free_port(), free_port()
        robot = f"benchweb{os.getpid()}"
        services, body = browser_body(
            ["router", "audio", "range", "vision", "motion", "voice", "learner"], new_token(), new_token()
        )
        overrides = body | {
            "robot": robot,
            "bus.connect": [f"tcp/127.0.0.1:{bus_port}"],
            "learner.data": str(work / "data"),
            "learner.steps": args.steps,
            "learner.durable": False,
            "learner.quiet": True,
            "web.listen": f"127.0.0.1:{web_port}",
            "motion.options.beat_seconds": 0.05,
            "learner.deadlines.talk": 8.0,
            "vision.options.model": "light",
        }
        launcher = Launcher(services, None, overrides, f"tcp/127.0.0.1:{bus_port}", work / "logs")
        lock = threading.Lock()
        frames: list[tuple[float, float]] = []  # (heard, taken) wall seconds
        asked: list[float] = []
        latencies: list[float] = []

        def on_frame(sample: zenoh.Sample) -> None:
            frame = decode_checked(sample.payload.to_bytes(), CameraFrame)
            with lock:
                frames.append((time.time(), frame.taken))

        def on_request(sample: zenoh.Sample) -> None:
            decode_checked(sample.payload.to_bytes(), SenseRequest)
            with lock:
                asked.append(time.time())

        def on_emotion(sample: zenoh.Sample) -> None:
            now = time.time()
            reading = decode_checked(sample.payload.to_bytes(), EmotionReading)
            with lock:
                used = next((taken for heard, taken in frames if asked and heard > asked[-1]), None)
                if used is not None and reading.emotion is not None:
                    latencies.append(now - used)

        try:
            launcher.start()
            session = open_session(BusSettings(connect=(f"tcp/127.0.0.1:{bus_port}",)))
            subscribers = [
                session.declare_subscriber(keys.web(robot, "frame"), on_frame),
                session.declare_subscriber(keys.sense(robot, "emotion"), on_request),
                session.declare_subscriber(keys.reading(robot, "emotion"), on_emotion),
            ]
            web = launcher.processes["web"]
            with sync_playwright() as playwright:
                context = chromium_with_fake_media(playwright, work / "profile", video, audio)
                deadline = time.monotonic() + 30
                while "web up for robot" not in web.log_text() and time.monotonic() < deadline:
                    time.sleep(0.05)
                console = context.new_page()
                console.goto(f"http://127.0.0.1:{web_port}/console?token={overrides['web.token']}")
                cpu_before, wall_before = cpu_seconds(web.pid), time.monotonic()
                context.new_page().goto(f"http://127.0.0.1:{web_port}/?token={overrides['web.avatar_token']}")
                launcher.wait("learner", timeout=60 + 30 * args.steps)
                cpu = (cpu_seconds(web.pid) - cpu_before) / (time.monotonic() - wall_before)
                rss = web.rss_kib() or 0
                time.sleep(0.3)  # the last record's way to the console
                shown = console.evaluate("window.manamiConsole.shown")
                sent = frames[-1][1] - frames[0][1] if len(frames) > 1 else 0.0
                context.close()
            for subscriber in subscribers:
                subscriber.undeclare()
            session.close()
        finally:
            launcher.stop()
    to_console = [s["shown"] - s["settled"] for s in shown]
    fps = (len(frames) - 1) / sent if sent else 0.0
    frame_ms = statistics.median(latencies) * 1000 if latencies else float("nan")
    console_ms = statistics.median(to_console) if to_console else float("nan")
    print(
        f"method: manami up --body browser, {args.steps} steps, headless Chromium with the astronaut at 320x240,"
        f" light model; {len(latencies)} emotion readings, {len(to_console)} steps shown"
    )
    print(
        f"frame leaving the page -> emotion reading on the bus: median {frame_ms:.1f} ms, max "
        f"{max(latencies) * 1000 if latencies else float('nan'):.1f} ms; target <= {TARGET_MS:.0f} ms: "
        f"{'met' if frame_ms <= TARGET_MS else 'MISSED'}"
    )
    print(
        f"step settled -> console showing it: median {console_ms:.1f} ms, max "
        f"{max(to_console) if to_console else float('nan'):.1f} ms; target <= {TARGET_MS:.0f} ms: "
        f"{'met' if console_ms <= TARGET_MS else 'MISSED'}"
    )
    print(
        f"web service at {fps:.1f} frames a second from the page: CPU {cpu * 100:.1f} % of one core,"
        f" resident memory {rss / 1024:.1f} MiB"
    )
    return 0 if frame_ms <= TARGET_MS and console_ms <= TARGET_MS else 1


if __name__ == "__main__":
    raise SystemExit(main())
