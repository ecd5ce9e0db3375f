"""Step overhead over the bus: all seven processes on loopback, compared with a raw Zenoh round trip.

Method. A Zenoh router and the seven services (audio, range, vision, motion, voice, participant,
learner) run as separate processes on loopback, as ``manami up`` starts them, with simulated
back-ends that answer at once and the participant in simulated time. The learner runs WARMUP + STEPS
steps back to back; a step's overhead is the time between the settle times (``StepRecord.time``) of
consecutive steps: one full cycle of about 16 one-way messages (action, 2 done reports, participant
response x3 listeners, 3 sense requests, 3 readings, step record), the Q update, the record appended
to the step log and fsynced (durable, the robot's default; a second session flushes only) and the
learner state saved at most once a second (``learner.checkpoint_seconds``). In the same run, a raw
Zenoh ping-pong between two peer processes through the same kind of router (a 124-byte payload, a
callback answering on Zenoh's thread) gives the round trip the step is compared with, and the raw
7-process chain of the same 16 messages (``bench/_raw_chain.py``: peers with ``lowlatency``,
callbacks on Zenoh's thread, the record fsynced, nothing decoded) gives the bus's own cost of the
same work. The raw chain and the durable session alternate, ``--rounds`` pairs, so that each pair
sees the same load: ``durable step / raw chain = R`` is the median of the pairs' ratios, manami's
overhead over the bus. Resident memory (VmRSS) of each service is read from /proc while the learner
runs, and the whole robot's PSS (the sum of every process's Pss in /proc/PID/smaps_rollup: shared
pages counted once). Each process's CPU a step (user + system time from /proc over the first half
of the measured steps) is printed for the durable step beside the raw chain's: on a machine of
few cores the seven processes keep them nearly busy, and a step's time follows its CPU. With
--tls, a third session (not durable) runs over mutual TLS with the router's ACL, as ``manami up
--tls`` starts it (every service then a client of the router), beside the plain one of the same
run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from bench.common import cpu_seconds_of, machine_line, percentile
from protocol.bus import wait_matched
from services.up.command import tls_identities
from protocol.services import UP_SERVICES
from protocol.steplog import read_steps
from services.up.launcher import Launcher
from services.up.processes import free_port

TARGET_MEDIAN_MS, TARGET_P99_MS, TARGET_RSS_MB, TARGET_CHAIN_RATIO = 3.0, 10.0, 40.0, 1.2


def filesystem(path: Path) -> str:
    result = subprocess.run(["df", "-T", str(path)], capture_output=True, text=True)
    lines = result.stdout.splitlines()
    return lines[-1].split()[1] if len(lines) > 1 else "?"


def pss_kib(pid: int) -> int:
    """A process's proportional set size (shared pages divided among their sharers), 0 when gone."""
    try:
        with open(f"/proc/{pid}/smaps_rollup", encoding="ascii") as rollup:
            for line in rollup:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


class StepCount:
    """The lines a step log has so far, read on from where the last look ended (a look reads only what is new)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lines = 0
        self._offset = 0

    def look(self) -> int:
        try:
            with self.path.open("rb") as log:
                log.seek(self._offset)
                data = log.read()
        except FileNotFoundError:
            return 0
        self._offset += len(data)
        self.lines += data.count(b"\n")
        return self.lines


def cpu_a_step(
    pids: Mapping[str, int], log: Path, first: int, last: int, running: Callable[[], bool], deadline: float
) -> dict[str, float]:
    """Each process's CPU (ms) a step from step ``first`` to step ``last`` of the run that writes ``log``
    (a line a step); ``{}`` if the run ends or ``deadline`` passes first."""
    count = StepCount(log)
    marks: list[tuple[int, dict[str, float]]] = []
    for target in (first, last):
        while (lines := count.look()) < target:
            if not running() or time.monotonic() > deadline:
                return {}
            time.sleep(0.05)
        marks.append((lines, cpu_seconds_of(pids)))
    (first_line, before), (last_line, after) = marks
    return {name: (after[name] - before[name]) * 1000 / (last_line - first_line) for name in after if name in before}


def run_session(
    folder: Path, steps: int, warmup: int, durable: bool, tls: Path | None = None
) -> tuple[list[float], dict[str, float], dict[str, float]]:
    """The steps' durations, each process's RSS and each one's CPU a step (``cpu_a_step``).

    ``tls``: the folder ``manami certs --out`` made; every service then gets its identity from it."""
    endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{free_port()}"
    robot = f"bench{os.getpid()}"
    overrides = {
        "robot": robot,
        "bus.connect": [endpoint],
        "learner.steps": warmup + steps,
        "learner.data": str(folder),
        "learner.durable": durable,
        "learner.quiet": True,
        "learner.wait_for": ["audio", "range", "vision", "motion", "voice", "participant"],
    }
    rss: dict[str, float] = {}
    identities = tls_identities(str(tls), list(UP_SERVICES)) if tls else None
    with Launcher(
        UP_SERVICES,
        None,
        overrides,
        endpoint,
        folder / "logs",
        learner_stdout=subprocess.DEVNULL,
        per_service=identities,
    ) as launcher:
        launcher.start()
        # CPU over the first half of the measured steps, then memory, the session under way
        pids = {name: process.pid for name, process in launcher.processes.items()}
        learner = launcher.processes["learner"]
        log = folder / "steps-frac.jsonl"
        cpu = cpu_a_step(pids, log, warmup, warmup + steps // 2, learner.running, time.monotonic() + 120)
        for name, process in launcher.processes.items():
            kib = process.rss_kib()
            if kib is not None:
                rss[name] = kib / 1024
        rss["PSS of the whole robot"] = sum(pss_kib(process.pid) for process in launcher.processes.values()) / 1024
        code = launcher.wait("learner", timeout=300)
        if code != 0:
            raise RuntimeError(f"learner exited with {code}; see {folder / 'logs'}")
    records = list(read_steps(folder / "steps-frac.jsonl"))
    if len(records) != warmup + steps or any(r.degraded for r in records):
        raise RuntimeError(f"{len(records)} records, {sum(r.degraded for r in records)} degraded; see {folder}")
    times = [r.time for r in records[warmup:]]
    # the first kept step's duration is measured from the last warm-up step
    deltas = [(b - a) * 1000 for a, b in zip([records[warmup - 1].time, *times], times)]
    return deltas, rss, cpu


PONG = """
import sys, threading, zenoh
from protocol.bus import BusSettings, open_session
session = open_session(BusSettings(connect=(sys.argv[1],)))
publisher = session.declare_publisher(sys.argv[2] + "/pong", congestion_control=zenoh.CongestionControl.BLOCK)
session.declare_subscriber(sys.argv[2] + "/ping", zenoh.handlers.Callback(
    lambda sample: publisher.put(sample.payload), indirect=False))
print("ready", flush=True)
sys.stdin.read()
"""


def ping_pong(count: int, warmup: int = 100) -> list[float]:
    import zenoh

    from protocol.bus import BusSettings, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"bench/{os.getpid()}"
    router = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "run", "router", "--listen", endpoint],
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    pong = None
    try:
        from services.up.processes import wait_for_port

        wait_for_port(endpoint, 20)
        pong = subprocess.Popen(
            [sys.executable, "-c", PONG, endpoint, prefix], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        assert pong.stdout is not None and pong.stdout.readline().strip() == "ready"
        arrived = threading.Event()
        with open_session(BusSettings(connect=(endpoint,))) as session:
            session.declare_subscriber(
                f"{prefix}/pong", zenoh.handlers.Callback(lambda s: arrived.set(), indirect=False)
            )
            publisher = session.declare_publisher(f"{prefix}/ping", congestion_control=zenoh.CongestionControl.BLOCK)
            payload = bytes(124)
            rtts = []
            wait_matched(publisher, 20)
            time.sleep(0.5)  # let the peers dial each other directly, as the services have by then
            for i in range(warmup + count):
                arrived.clear()
                started = time.perf_counter()
                publisher.put(payload)
                if not arrived.wait(2.0):
                    raise RuntimeError(f"ping {i} got no pong")
                if i >= warmup:
                    rtts.append((time.perf_counter() - started) * 1000)
        return rtts
    finally:
        for process in (pong, router):
            if process is not None:
                if process.stdin:
                    process.stdin.close()
                process.terminate()
                try:
                    process.wait(5)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
                if process.stdout:
                    process.stdout.close()


#: a raw chain with no end by then has stalled (zenoh 1.10's lowlatency transport, about 1 run in 10 here)
RAW_CHAIN_SECONDS = 60.0
#: times a stalled raw chain is run again
RAW_CHAIN_TRIES = 3


class RawChainStalled(RuntimeError):
    pass


def raw_chain(folder: Path, steps: int, warmup: int) -> tuple[list[float], dict[str, float]]:
    """The step's 16 messages over 7 raw Zenoh peer processes and a router (``bench._raw_chain``):
    the steps' durations and each process's CPU a step (``cpu_a_step``)."""
    from services.up.processes import wait_for_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"rawchain/{os.getpid()}"
    folder.mkdir(parents=True, exist_ok=True)

    def start(role: str, *extra: str) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", "bench._raw_chain", role, endpoint, prefix, *extra],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    processes: dict[str, subprocess.Popen[str]] = {}
    try:
        processes["router"] = start("router")
        wait_for_port(endpoint, 20)
        for role in ("motion", "voice", "participant", "audio", "range", "vision"):
            processes[role] = start(role)
        for process in processes.values():
            assert process.stdout is not None and process.stdout.readline().strip() == "ready"
        learner = processes["learner"] = start("learner", str(warmup + steps), str(folder / "raw-steps.log"))
        deadline = time.monotonic() + RAW_CHAIN_SECONDS + steps * 0.01
        pids = {role: process.pid for role, process in processes.items()}
        cpu = cpu_a_step(
            pids, folder / "raw-steps.log", warmup, warmup + steps // 2, lambda: learner.poll() is None, deadline
        )
        try:
            out, _ = learner.communicate(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            raise RawChainStalled(f"the raw chain has not ended in {RAW_CHAIN_SECONDS + steps * 0.01:g} s") from None
        if learner.returncode != 0:
            raise RuntimeError(f"the raw chain's learner exited with {learner.returncode}")
        times = [float(line) for line in out.split()]
        return [(b - a) * 1000 for a, b in zip(times[warmup - 1 :], times[warmup:])], cpu
    finally:
        for process in processes.values():
            if process.stdin and not process.stdin.closed:
                process.stdin.close()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            if process.stdout:
                process.stdout.close()


def cpu_line(durable: list[dict[str, float]], chain: list[dict[str, float]]) -> str:
    """Each process's CPU a step, the median of the rounds, manami's durable step beside the raw chain's."""

    def median(rounds: list[dict[str, float]], name: str) -> float | None:
        values = [cpu[name] for cpu in rounds if name in cpu]
        return statistics.median(values) if values else None

    def ms(value: float | None) -> str:
        return "?" if value is None else f"{value:.2f}"

    names = sorted({name for cpu in durable + chain for name in cpu})
    each = ", ".join(f"{name} {ms(median(durable, name))} ({ms(median(chain, name))})" for name in names)
    totals = [statistics.median([sum(cpu.values()) for cpu in rounds if cpu] or [0.0]) for rounds in (durable, chain)]
    ratio = f"{totals[0] / totals[1]:.2f}" if totals[1] else "?"
    return (
        f"  CPU a step, ms, durable step (raw chain), the median of the rounds: {each}; all processes"
        f" {totals[0]:.2f} ({totals[1]:.2f}): {ratio}x"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.bus_step", description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--data", default=None, help="folder for the sessions (default: a temporary one in ./data)")
    parser.add_argument(
        "--rounds", type=int, default=3, help="pairs of (raw chain, durable step) run one after the other"
    )
    parser.add_argument("--tls", action="store_true", help="also a session over mutual TLS with the ACL")
    args = parser.parse_args(argv)
    base = Path(args.data) if args.data else Path("data")
    base.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix="bench-bus-step-", dir=base))
    print("bench.bus_step: one interaction step over the bus vs a raw Zenoh round trip")
    print(machine_line("eclipse-zenoh", "msgspec", "numpy"))
    print(f"method: {__doc__.split('Method. ', 1)[1].split(chr(10) + chr(10))[0].replace(chr(10), ' ')}")
    print(f"data folder: {folder} ({filesystem(folder)})")
    try:
        rtts = ping_pong(args.steps)
        rtt_median = statistics.median(rtts)
        print(
            f"raw zenoh ping-pong ({len(rtts)} round trips, 124 B): median {rtt_median:.3f} ms, "
            f"p99 {percentile(rtts, 99):.3f} ms"
        )
        # the raw chain and the durable step alternate, a pair a round: on a shared machine the load
        # drifts, and each ratio compares two runs made side by side
        ratios, chains, durables = [], [], []
        cpu_chain: list[dict[str, float]] = []
        cpu_durable: list[dict[str, float]] = []
        for round_ in range(1, args.rounds + 1):
            for attempt in range(1, RAW_CHAIN_TRIES + 1):
                try:
                    chain, cpu = raw_chain(folder / f"raw-{round_}-{attempt}", args.steps, args.warmup)
                    cpu_chain.append(cpu)
                    break
                except RawChainStalled as stalled:
                    print(f"round {round_}: {stalled} (stalled); run again", flush=True)
            else:
                raise RawChainStalled(f"the raw chain stalled {RAW_CHAIN_TRIES} times in a row")
            deltas, rss, cpu = run_session(folder / f"durable-{round_}", args.steps, args.warmup, True)
            cpu_durable.append(cpu)
            chain_median, median = statistics.median(chain), statistics.median(deltas)
            chains.append(chain)
            durables.append(deltas)
            ratios.append(median / chain_median)
            print(
                f"round {round_}: raw chain median {chain_median:.3f} ms, durable step median {median:.3f} ms:"
                f" {median / chain_median:.2f}",
                flush=True,
            )
        chain, deltas = [x for c in chains for x in c], [x for d in durables for x in d]
        chain_median = statistics.median(chain)
        print(
            f"raw zenoh chain (7 peer processes + router, lowlatency, callbacks on Zenoh's thread, the record"
            f" fsynced; {len(chain)} steps): median {chain_median:.3f} ms, p99 {percentile(chain, 99):.3f} ms"
        )
        failed = []
        median, p99 = statistics.median(deltas), percentile(deltas, 99)
        print(
            f"step, durable (the log fsynced every step): {len(deltas)} steps, median {median:.3f} ms, p99 {p99:.3f}"
            f" ms, max {max(deltas):.3f} ms; step / round trip = {median / rtt_median:.1f}"
        )
        print("  RSS MiB: " + ", ".join(f"{name} {mb:.1f}" for name, mb in rss.items()))
        print(cpu_line(cpu_durable, cpu_chain))
        ratio = statistics.median(ratios)
        print(f"durable step / raw chain = {ratio:.2f} (the median of the {len(ratios)} rounds' ratios)")
        if ratio > TARGET_CHAIN_RATIO:
            failed.append(f"durable step / raw chain {ratio:.2f} > {TARGET_CHAIN_RATIO}")
        if median > TARGET_MEDIAN_MS:
            failed.append(f"median {median:.3f} ms > {TARGET_MEDIAN_MS} ms")
        if p99 > TARGET_P99_MS:
            failed.append(f"p99 {p99:.3f} ms > {TARGET_P99_MS} ms")
        over = {
            n: round(mb, 1)
            for n, mb in rss.items()
            if n not in ("vision", "PSS of the whole robot") and mb > TARGET_RSS_MB
        }
        if over:
            failed.append(f"RSS over {TARGET_RSS_MB} MB: {over}")
        deltas, _, _ = run_session(folder / "not-durable", args.steps, args.warmup, False)
        plain_median = statistics.median(deltas)
        print(
            f"step, not durable (flush only): {len(deltas)} steps, median {plain_median:.3f} ms, p99"
            f" {percentile(deltas, 99):.3f} ms, max {max(deltas):.3f} ms; step / round trip ="
            f" {plain_median / rtt_median:.1f}"
        )
        if args.tls:
            from services.certs.command import make_certificates

            make_certificates(folder / "certs", robot_hosts=[], pc_hosts=[], days=2)
            deltas, _, _ = run_session(folder / "tls", args.steps, args.warmup, False, tls=folder / "certs")
            median = statistics.median(deltas)
            print(
                f"step, not durable, mutual TLS + ACL (clients of the router): {len(deltas)} steps, median "
                f"{median:.3f} ms, p99 {percentile(deltas, 99):.3f} ms, max {max(deltas):.3f} ms; "
                f"/ plain not durable = {median / plain_median:.2f}"
            )
        print(
            f"targets (durable): median <= {TARGET_MEDIAN_MS} ms, p99 <= {TARGET_P99_MS} ms, RSS <= "
            f"{TARGET_RSS_MB} MB for each service but vision: "
            + ("met" if not failed else "MISSED: " + "; ".join(failed))
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
