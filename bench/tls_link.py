"""What mutual TLS and the router's ACL cost on the learner-robot link.

    .venv/bin/python -m bench.tls_link [--round-trips N] [--opens N]

Method: a router in its own process (spawned), and two client sessions in this process: the
"robot" echoes every action command it receives as a done report, the "learner" puts a command
and waits for the report (one round trip = 2 one-way messages through the router, 60 B payload,
congestion control BLOCK). Three set-ups on loopback: plain TCP, TLS (mTLS) with access control
off, and TLS with the deployed ACL (deploy/zenoh/router-tls.json5). Also the time zenoh.open takes
for a client to connect. Certificates are made fresh in a temporary folder by ``manami certs``.
Figures are medians and 99th percentiles of one run; compare the set-ups against each other.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from services.cli import main as manami
from services.common.security import (
    ROBOT_TLS_CONFIG,
    ROUTER_TLS_CONFIG,
    TlsFiles,
    insert_entries,
    load_config,
    tls_config,
    tls_endpoint,
)

ACTION = "manami/bench/learner/action"
DONE = "manami/bench/motion/done"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def plain_entries(mode: str) -> dict[str, Any]:
    return {"mode": mode, "scouting/multicast/enabled": False, "scouting/gossip/enabled": False}


def run_router(config_path: str | None, entries: dict[str, Any], ready: Any, stop: Any) -> None:
    config = load_config(config_path) if config_path else zenoh.Config()
    insert_entries(config, entries)
    with zenoh.open(config):
        ready.set()
        stop.wait(600)


def client(setup: str, endpoint: str, tls_dir: Path | None) -> zenoh.Config:
    if setup == "tcp":
        return insert_entries(zenoh.Config(), {**plain_entries("client"), "connect/endpoints": [endpoint]})
    config = load_config(ROBOT_TLS_CONFIG)
    assert tls_dir is not None
    return insert_entries(config, {"connect/endpoints": [endpoint], **tls_config(TlsFiles.from_dir(tls_dir))})


def percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


def measure(setup: str, certs: Path, round_trips: int, opens: int) -> dict[str, float]:
    port = free_port()
    if setup == "tcp":
        endpoint = f"tcp/127.0.0.1:{port}"
        router_path, router_entries = None, {**plain_entries("router"), "listen/endpoints": [endpoint]}
    else:
        endpoint = tls_endpoint("localhost", port)
        router_path = str(ROUTER_TLS_CONFIG)
        router_entries = {"listen/endpoints": [tls_endpoint("127.0.0.1", port)],
                          **tls_config(TlsFiles.from_dir(certs / "robot"))}
        if setup == "tls":
            router_entries["access_control/enabled"] = False
    spawn = multiprocessing.get_context("spawn")
    ready, stop = spawn.Event(), spawn.Event()
    router = spawn.Process(target=run_router, args=(router_path, router_entries, ready, stop))
    router.start()
    try:
        if not ready.wait(30):
            raise RuntimeError(f"{setup}: the router did not start")
        open_ms = []
        for _ in range(opens):
            started = time.perf_counter()
            session = zenoh.open(client(setup, endpoint, certs / "pc"))
            open_ms.append((time.perf_counter() - started) * 1e3)
            session.close()
        with zenoh.open(client(setup, endpoint, certs / "robot")) as robot, \
                zenoh.open(client(setup, endpoint, certs / "pc")) as learner:
            done_publisher = robot.declare_publisher(DONE, congestion_control=zenoh.CongestionControl.BLOCK)
            robot.declare_subscriber(ACTION, lambda sample: done_publisher.put(sample.payload))
            arrived = threading.Event()
            learner.declare_subscriber(DONE, lambda sample: arrived.set())
            action_publisher = learner.declare_publisher(ACTION, congestion_control=zenoh.CongestionControl.BLOCK)
            payload = b"x" * 60
            deadline = time.monotonic() + 10
            while not arrived.is_set():  # routes up
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{setup}: no done report came back")
                action_publisher.put(payload)
                arrived.wait(0.1)
            rtt_us = []
            for _ in range(round_trips):
                arrived.clear()
                started = time.perf_counter()
                action_publisher.put(payload)
                if not arrived.wait(5):
                    raise RuntimeError(f"{setup}: a round trip took more than 5 s")
                rtt_us.append((time.perf_counter() - started) * 1e6)
    finally:
        stop.set()
        router.join(30)
    return {
        "open_ms_median": statistics.median(open_ms), "open_ms_p99": percentile(open_ms, 0.99),
        "rtt_us_median": statistics.median(rtt_us), "rtt_us_p99": percentile(rtt_us, 0.99),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--round-trips", type=int, default=2000)
    parser.add_argument("--opens", type=int, default=20)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}")
    print(f"python {platform.python_version()}, eclipse-zenoh {zenoh.__version__ if hasattr(zenoh, '__version__') else '?'}")
    print(f"method: {args.round_trips} round trips and {args.opens} client opens per set-up (see --help)")
    with tempfile.TemporaryDirectory() as folder:
        certs = Path(folder) / "certs"
        assert manami(["certs", "--out", str(certs), "--days", "1"]) == 0
        results = {setup: measure(setup, certs, args.round_trips, args.opens) for setup in ("tcp", "tls", "tls+acl")}
    base = results["tcp"]["rtt_us_median"]
    print(f"{'set-up':10} {'open ms':>9} {'p99':>7} {'RTT us':>8} {'p99':>7} {'RTT vs tcp':>11}")
    for setup, figures in results.items():
        print(f"{setup:10} {figures['open_ms_median']:9.2f} {figures['open_ms_p99']:7.2f} "
              f"{figures['rtt_us_median']:8.0f} {figures['rtt_us_p99']:7.0f} {figures['rtt_us_median'] / base:10.2f}x")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
