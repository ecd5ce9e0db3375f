"""How many sessions one learner host serves: N robots' learners in one process, paced and flat out.

Method. A Zenoh router, the six simulated services as one fleet process each (participant, audio,
range, vision, motion, voice, each serving all N robots: ``robots = [...]``) and the learner host
(``bench/_scale_host.py``, a ``LearnerHost`` with N sessions, the log fsynced every step) run as
separate processes on loopback. Paced: the simulated person answers after talking as long as a
person would (0-15 s) and each session takes a step every 10 s (``learner.step_interval``);
sessions arrive evenly over the first 10 s; the figures are taken over the next ``--seconds``. As
fast as possible: the person answers at once, no interval, all sessions at once. A step's overhead
is the time from its action command to its record being durable, less the person's talk (paced);
a paced step is late when it began more than 1 s after its turn (the host did not keep up). CPU and
memory are the host's (getrusage, VmRSS less its RSS before the first session), divided by N.
``python -m bench.scale --sessions N`` ends with the line
``sessions N: paced p50 A ms, p99 B ms, C MiB a session, D steps/s``.

Past one host (``--two-hosts N``, root): a lab namespace holds router A and the fleet services of
all N robots; a second namespace holds router B, meshed with A over a veth link. Learner host 1
(beside A) serves the first N/2 sessions, host 2 (beside B, every message through both routers) the
others, paced. Their steps a second are printed apart and summed; halfway through, host 2 is killed
(SIGKILL) and host 1's steps a second before and after show that its sessions go on.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.common import cpu_seconds_of, machine_line, percentile
from protocol.codec import decode_json
from protocol.messages import StepRecord
from services.up.processes import ServiceProcess, free_port, service_argv, wait_for_port

SERVICES = ("participant", "audio", "range", "vision", "motion", "voice")
PACED_INTERVAL = 10.0
TARGET_P99_MS, TARGET_MIB = 50.0, 1.0


def config_text(robots: list[str], endpoint: str, data: Path, paced: bool) -> str:
    names = ", ".join(f'"{r}"' for r in robots)
    return f"""robot = "{robots[0]}"
robots = [{names}]

[bus]
connect = ["{endpoint}"]
lowlatency = false  # a fleet's router too: see [bus] lowlatency in deploy/manami.toml

[learner]
data = "{data}"
quiet = true
durable = true
startup_timeout = 30.0
step_interval = {PACED_INTERVAL if paced else 0.0}
wait_for = {json.dumps(list(SERVICES))}

[participant]
paced = {"true" if paced else "false"}
"""


class Fleet:
    """A router and the six fleet services of ``robots``; ``host`` runs a learner host on them."""

    def __init__(
        self, folder: Path, robots: list[str], paced: bool, namespace: str | None = None, listen: str | None = None
    ) -> None:
        self.folder = folder
        self.robots = robots
        self.wrapper = ["ip", "netns", "exec", namespace] if namespace else []
        self.listen = listen or f"tcp/127.0.0.1:{free_port()}"
        self.endpoint = f"tcp/127.0.0.1:{self.listen.rsplit(':', 1)[1]}"
        self.config = folder / "manami.toml"
        folder.mkdir(parents=True, exist_ok=True)
        self.config.write_text(config_text(robots, self.endpoint, folder / "data", paced))
        self.processes: list[ServiceProcess] = []

    def __enter__(self) -> Fleet:
        logs = self.folder / "logs"
        self.processes.append(
            ServiceProcess(
                "router",
                [*self.wrapper, *service_argv("router", self.config, {"router.listen": [self.listen]})],
                log_path=logs / "router.log",
            )
        )
        if self.wrapper:
            time.sleep(2.0)  # its port is in another namespace: its services retry until it is up
        else:
            wait_for_port(self.endpoint, 30)
        for name in SERVICES:
            self.processes.append(
                ServiceProcess(
                    name, [*self.wrapper, *service_argv(name, self.config, {})], log_path=logs / f"{name}.log"
                )
            )
        deadline = time.monotonic() + 60 + len(self.robots) / 20
        for process in self.processes[1:]:
            marker = f"{process.name} up for robot {self.robots[-1]}"
            while marker not in process.log_text():
                if not process.running() or time.monotonic() > deadline:
                    raise RuntimeError(f"{process.name} did not start: {process.log_text()[-2000:]}")
                time.sleep(0.1)
        return self

    def cpu_seconds(self) -> dict[str, float]:
        """CPU seconds each fleet process has used so far (utime + stime from /proc)."""
        return cpu_seconds_of({process.name: process.pid for process in self.processes})

    def host(self, seconds: float, stagger: float) -> dict[str, Any]:
        before = self.cpu_seconds()
        result = subprocess.run(
            [sys.executable, "-m", "bench._scale_host", str(self.config), str(seconds), "--stagger", str(stagger)],
            capture_output=True,
            text=True,
            timeout=seconds + stagger + 300,
        )
        if result.returncode != 0:
            raise RuntimeError(f"the learner host exited with {result.returncode}: {result.stderr[-3000:]}")
        figures = json.loads(result.stdout.splitlines()[-1])
        after = self.cpu_seconds()
        figures["fleet_cpu_s"] = {name: after[name] - before.get(name, 0.0) for name in after}
        return figures

    def start_host(
        self,
        seconds: float,
        stagger: float,
        first: int,
        count: int,
        namespace: str | None = None,
        connect: str | None = None,
    ) -> subprocess.Popen[str]:
        """A learner host of ``robots[first:first+count]`` in ``namespace`` (default: the fleet's)."""
        wrapper = ["ip", "netns", "exec", namespace] if namespace else self.wrapper
        config = self.config
        if connect:
            config = self.folder / f"host-{first}.toml"
            config.write_text(
                self.config.read_text().replace(f'connect = ["{self.endpoint}"]', f'connect = ["{connect}"]')
            )
        return subprocess.Popen(
            [
                *wrapper,
                sys.executable,
                "-m",
                "bench._scale_host",
                str(config),
                str(seconds),
                "--stagger",
                str(stagger),
                "--first",
                str(first),
                "--count",
                str(count),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def __exit__(self, *exc: object) -> None:
        for process in reversed(self.processes):
            process.stop(timeout=10)


def two_hosts(base: Path, n: int, seconds: float) -> None:
    from services.testing import Lab

    robots = [f"s{os.getpid()}t{i}" for i in range(n)]
    network = Lab(1)
    network.setup()
    try:
        with Fleet(
            base / "two-hosts", robots, paced=True, namespace=network.lab, listen=f"tcp/0.0.0.0:{free_port()}"
        ) as fleet:
            port = fleet.endpoint.rsplit(":", 1)[1]
            far = f"tcp/{network.host_ip(0)}:{port}"
            router_b = ServiceProcess(
                "router-b",
                [
                    *network.run_in(network.hosts[0]),
                    *service_argv(
                        "router",
                        fleet.config,
                        {
                            "router.listen": [f"tcp/0.0.0.0:{port}"],
                            "router.connect": [f"tcp/{network.lab_ip(0)}:{port}"],
                        },
                    ),
                ],
                log_path=fleet.folder / "logs" / "router-b.log",
            )
            fleet.processes.append(router_b)
            time.sleep(2.0)  # router B, in its namespace, meshes with A
            half = n // 2
            total = seconds + PACED_INTERVAL
            first = fleet.start_host(total, stagger=PACED_INTERVAL, first=0, count=half)
            second = fleet.start_host(
                total, stagger=PACED_INTERVAL, first=half, count=n - half, namespace=network.hosts[0], connect=far
            )
            time.sleep(PACED_INTERVAL + seconds / 2)
            killed, killed_wall = time.monotonic(), time.time()
            second.kill()
            second.wait()
            out, err = first.communicate(timeout=total + 300)
            if first.returncode != 0:
                raise RuntimeError(f"learner host 1 exited with {first.returncode}: {err[-3000:]}")
            figures = json.loads(out.splitlines()[-1])
            # both hosts' steps a second over the half before the kill, from their sessions' step logs
            window = seconds / 2
            per_host = [0, 0]
            for index, robot in enumerate(robots):
                log = fleet.folder / "data" / robot / "steps-frac.jsonl"
                lines = log.read_bytes().splitlines(keepends=True) if log.exists() else []
                records = [
                    decode_json(line, StepRecord) for line in lines if line.endswith(b"\n")
                ]  # a kill may tear one
                per_host[index >= half] += sum(killed_wall - window <= r.time < killed_wall for r in records)
    finally:
        network.teardown()
    rates = [count / window for count in per_host]
    print(
        f"two hosts, both running: host 1 {rates[0]:.1f} + host 2 {rates[1]:.1f} = {sum(rates):.1f} steps/s"
        f" (paced, expected {n / PACED_INTERVAL:.1f}: each host's sessions at their pace, through two routers)"
    )
    times = figures["times"]
    start, end = min(times), max(times)
    before = sum(t < killed for t in times) / max(killed - start, 1e-9)
    after = sum(t >= killed for t in times) / max(end - killed, 1e-9)
    print(
        f"two hosts, {n} paced sessions split {n // 2} + {n - n // 2}: host 1 {before:.1f} steps/s while both ran"
        f" (expected {half / PACED_INTERVAL:.1f}), host 2 killed: host 1 {after:.1f} steps/s after,"
        f" {figures['late']} of {figures['steps']} of its steps late, {figures['failed']} sessions failed"
    )


def summary(figures: dict[str, Any]) -> dict[str, float]:
    overheads = figures["overheads_ms"] or [float("nan")]
    n = figures["sessions"]
    return {
        "steps_per_s": figures["steps"] / figures["seconds"],
        "p50": statistics.median(overheads),
        "p99": percentile(overheads, 99),
        "max": max(overheads),
        "mib": (figures["rss_mib"] - figures["baseline_mib"]) / n,
        "cpu_percent": 100 * figures["cpu_s"] / figures["seconds"] / n,
        "host_cpu_percent": 100 * figures["cpu_s"] / figures["seconds"],
        "late": figures["late"],
        "steps": figures["steps"],
        "failed": figures["failed"],
        "fleet": ", ".join(f"{name} {cpu:.1f}" for name, cpu in figures.get("fleet_cpu_s", {}).items()),
        "host_cpu_s": figures["cpu_s"],
    }


def run_size(base: Path, n: int, seconds: float, fast_seconds: float) -> dict[str, dict[str, float]]:
    robots = [f"s{os.getpid()}n{i}" for i in range(n)]
    results = {}
    if fast_seconds:
        with Fleet(base / f"fast-{n}", robots, paced=False) as fleet:
            results["fast"] = summary(fleet.host(fast_seconds, stagger=0.0))
    with Fleet(base / f"paced-{n}", robots, paced=True) as fleet:
        results["paced"] = summary(fleet.host(seconds, stagger=PACED_INTERVAL))
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.scale", description=__doc__.split("\n")[0])
    parser.add_argument("--sessions", type=int, action="append", help="N (repeatable; default 1, 10, 100, 1000)")
    parser.add_argument("--seconds", type=float, default=40.0, help="paced: seconds measured after the arrivals")
    parser.add_argument("--fast-seconds", type=float, default=15.0, help="as fast as possible: seconds (0: skip)")
    parser.add_argument(
        "--two-hosts",
        type=int,
        metavar="N",
        help="N paced sessions split over two hosts and two routers in network namespaces (root), instead of the sizes",
    )
    parser.add_argument("--data", default="data", help="where the sessions' folders go (a temporary folder in it)")
    args = parser.parse_args(argv)
    sizes = args.sessions or [1, 10, 100, 1000]
    base = Path(args.data)
    base.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix="bench-scale-", dir=base))
    print("bench.scale: learner sessions in one host process")
    print(machine_line("eclipse-zenoh", "msgspec", "numpy"))
    print(f"method: {__doc__.split('Method. ', 1)[1].split('``python -m')[0].replace(chr(10), ' ').strip()}")
    last = ""
    try:
        if args.two_hosts:
            two_hosts(folder, args.two_hosts, args.seconds)
            return 0
        for n in sizes:
            results = run_size(folder, n, args.seconds, args.fast_seconds)
            if "fast" in results:
                fast = results["fast"]
                print(
                    f"N={n} as fast as possible: {fast['steps_per_s']:.1f} steps/s, step overhead p50 "
                    f"{fast['p50']:.2f} ms, p99 {fast['p99']:.2f} ms; host CPU {fast['host_cpu_percent']:.0f}% of a"
                    f" core, {fast['mib'] * 1024:.0f} KiB a session; CPU s of the host {fast['host_cpu_s']:.1f} and the"
                    f" fleet's processes: {fast['fleet']} (the run's whole time, start-up included)",
                    flush=True,
                )
            paced = results["paced"]
            keeping_up = (
                "keeps up"
                if not paced["late"] and not paced["failed"]
                else (
                    f"does NOT keep up: {paced['late']:.0f} of {paced['steps']:.0f} steps late, {paced['failed']:.0f} failed"
                )
            )
            print(
                f"N={n} paced (a step every {PACED_INTERVAL:g} s): {paced['steps_per_s']:.1f} steps/s, overhead p50 "
                f"{paced['p50']:.2f} ms, p99 {paced['p99']:.2f} ms, max {paced['max']:.1f} ms; CPU "
                f"{paced['cpu_percent']:.3f}% of a core and {paced['mib'] * 1024:.0f} KiB a session; {keeping_up}",
                flush=True,
            )
            last = (
                f"sessions {n}: paced p50 {paced['p50']:.2f} ms, p99 {paced['p99']:.2f} ms, "
                f"{paced['mib']:.2f} MiB a session, {paced['steps_per_s']:.1f} steps/s"
            )
        print(f"goal: 1000 paced sessions with p99 <= {TARGET_P99_MS:g} ms and <= {TARGET_MIB:g} MiB a session")
        print(last)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
