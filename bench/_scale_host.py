"""The learner host of ``bench.scale``: N sessions in this process, its figures as one JSON line.

``python -m bench._scale_host CONFIG SECONDS [--first N] [--count N] [--stagger SECONDS]``: serves
``robots[first:first+count]`` of CONFIG for SECONDS after the last session was added (sessions are
added evenly over ``--stagger`` seconds, as people arrive, not all in one instant), then prints
``{"steps": ..., "overheads_ms": [...], "late": ..., "cpu_s": ..., "rss_mib": ..., ...}``.

A step's overhead is what the host and the bus add to it: the time from its action command to its
record being durable, less the person's talk (the paced person answers after talking that long).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import threading
import time

from protocol.messages import StepRecord
from services.config import load_config
from services.common.fleet_node import FleetNode
from services.learner.host import LearnerHost, Session


def rss_mib() -> float:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("config")
    parser.add_argument("seconds", type=float)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--count", type=int, default=0)
    parser.add_argument("--stagger", type=float, default=0.0)
    parser.add_argument("--until-stdin", action="store_true", help="run until stdin closes (a host that may be killed)")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    robots = config.robots[args.first : args.first + args.count] if args.count else config.robots[args.first :]
    paced = config.participant.paced
    lock = threading.Lock()
    overheads: list[float] = []
    times: list[float] = []  # monotonic (system-wide) when each measured step was committed
    late = 0
    measuring = threading.Event()

    def on_step(session: Session, began: float, committed: float, record: StepRecord) -> None:
        nonlocal late
        if not measuring.is_set():
            return
        talk = (record.talk_seconds or 0.0) if paced else 0.0
        with lock:
            overheads.append((committed - began - talk) * 1000)
            times.append(committed)
            interval = config.learner.step_interval
            # late: the step began more than a second after its turn (the host did not keep up)
            if interval and session.steps > 1 and began - session.scheduled > 1.0:
                late += 1

    with FleetNode("learner", config) as node:
        baseline = rss_mib()
        host = LearnerHost(config, node, on_step=on_step)
        try:
            started = time.monotonic()
            for index, robot in enumerate(robots):
                time.sleep(max(0.0, started + index * args.stagger / len(robots) - time.monotonic()))
                host.add(robot)
            while len(host.sessions) + len(host.failed) < len(robots):  # opened on the writer threads
                time.sleep(0.05)
            measuring.set()
            cpu_before, wall_before = cpu_seconds(), time.monotonic()
            steps_before = sum(s.steps for s in host.sessions.values())
            if args.until_stdin:
                sys.stdin.read()
            else:
                time.sleep(args.seconds)
            cpu, wall = cpu_seconds() - cpu_before, time.monotonic() - wall_before
            steps = sum(s.steps for s in host.sessions.values()) - steps_before
            memory = rss_mib()
            with lock:
                figures = {
                    "sessions": len(robots),
                    "steps": steps,
                    "seconds": wall,
                    "cpu_s": cpu,
                    "rss_mib": memory,
                    "baseline_mib": baseline,
                    "late": late,
                    "failed": len(host.failed),
                    "overheads_ms": overheads,
                    "times": times,
                }
        finally:
            host.close()
    print(json.dumps(figures), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
