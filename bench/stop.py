"""How long ``manami up`` takes to stop: SIGTERM to it, or to its whole process group, mid-session.

Method. ``manami up --steps 0`` (every service, simulated back-ends) runs on a free loopback port,
with the participant answering at once or ``--paced`` (then a reading is being waited for when the
signal comes), and long deadlines (talk, emotion 30 s: a wait the stop did not cut short would show).
After two logged steps the signal goes to ``manami up`` alone, or to it and every service at once
(as a terminal's Ctrl-C or ``timeout`` sends it); the time is from the signal until the last of
these processes has ended (read from /proc, a zombie counts as ended). Target: under 1 s, exit code
0. Each case runs ``--runs`` times; the figures are the median and the worst.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import machine_line
from protocol.services import UP_SERVICES
from protocol.steplog import last_logged_step
from services.up.processes import free_port

TARGET_SECONDS = 1.0


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def stop_once(paced: bool, group: bool, folder: Path) -> tuple[float, int]:
    """Seconds from the signal to the last process gone, and manami up's exit code."""
    argv = [
        sys.executable,
        "-m",
        "services.cli",
        "up",
        "--steps",
        "0",
        "--data",
        str(folder),
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--set",
        "learner.deadlines.talk=30",
        "--set",
        "learner.deadlines.emotion=30",
        *(["--paced"] if paced else []),
    ]
    up = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while last_logged_step(folder / "steps-frac.jsonl") < 2 or len(_children(up.pid)) < len(UP_SERVICES):
            if time.monotonic() > deadline or up.poll() is not None:
                raise RuntimeError("manami up did not reach two steps")
            time.sleep(0.05)
        pids = [up.pid, *_children(up.pid)]
        sent = time.monotonic()
        for pid in pids if group else [up.pid]:
            os.kill(pid, signal.SIGTERM)
        while any(_alive(pid) for pid in pids):
            time.sleep(0.002)
        return time.monotonic() - sent, up.wait()
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.stop", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs of each case (default 3)")
    args = parser.parse_args(argv)
    print(machine_line("eclipse-zenoh", "msgspec"))
    worst_of_all, status = 0.0, 0
    with tempfile.TemporaryDirectory(prefix="manami-bench-stop-") as tmp:
        for paced in (False, True):
            for group in (False, True):
                seconds, codes = [], set()
                for run in range(args.runs):
                    took, code = stop_once(paced, group, Path(tmp) / f"{paced}-{group}-{run}")
                    seconds.append(took)
                    codes.add(code)
                worst_of_all = max(worst_of_all, max(seconds))
                status |= int(codes != {0})
                print(
                    f"{'paced' if paced else 'fast ':5} SIGTERM to {'the group  ' if group else 'manami up  '}"
                    f" median {statistics.median(seconds):.3f} s, worst {max(seconds):.3f} s,"
                    f" exit codes {sorted(codes)}",
                    flush=True,
                )
    met = worst_of_all < TARGET_SECONDS
    print(f"worst {worst_of_all:.3f} s: {'meets' if met else 'misses'} the {TARGET_SECONDS:g} s target")
    return status or (0 if met else 1)


if __name__ == "__main__":
    sys.exit(main())
