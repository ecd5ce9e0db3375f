"""What mutual TLS and the router's ACL cost on the learner-robot link.

    .venv/bin/python -m bench.tls_link [--round-trips N] [--opens N]

Method: a router in its own process (spawned), and two client sessions in this process: the
"robot" echoes every action command it receives as a done report, the "learner" puts a command
and waits for the report (one round trip = 2 one-way messages through the router, 60 B payload,
congestion control BLOCK). Three set-ups on loopback, side by side and measured in turns: plain TCP, TLS (mTLS) with access control
off, and TLS with the ACL the router makes from the service table. Also the time zenoh.open takes
for a client to connect. Certificates are made fresh in a temporary folder by ``manami certs``.
Figures are medians and 99th percentiles of one run; compare the set-ups against each other.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from services.certs.acl import access_control
from services.certs.command import make_certificates
from services.common.identities import LEARNER_COMMON_NAME
from protocol.tls import TlsFiles, insert_entries, tls_config, tls_endpoint
from services.common.security import ROBOT_TLS_CONFIG, ROUTER_TLS_CONFIG, load_config
from bench.common import machine_line, percentile

ROBOT = "bench"
ACTION = f"manami/{ROBOT}/learner/action"
DONE = f"manami/{ROBOT}/motion/done"
PAYLOAD = b"x" * 60
ROUNDS = 10  # the set-ups take turns, so a slow moment of the machine hits them alike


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


class Link:
    """One set-up: its router process and a robot/learner pair of sessions through it."""

    def __init__(self, setup: str, certs: Path) -> None:
        self.setup, self.certs = setup, certs
        port = free_port()
        if setup == "tcp":
            self.endpoint = f"tcp/127.0.0.1:{port}"
            router_path, entries = None, {**plain_entries("router"), "listen/endpoints": [self.endpoint]}
        else:
            self.endpoint = tls_endpoint("localhost", port)
            router_path = str(ROUTER_TLS_CONFIG)
            entries = {
                "listen/endpoints": [tls_endpoint("127.0.0.1", port)],
                **tls_config(TlsFiles.from_dir(certs / "robot" / "router")),
                # what `manami run router` enforces for this robot
                "access_control": access_control([ROBOT], [LEARNER_COMMON_NAME]),
            }
            if setup == "tls":
                entries["access_control/enabled"] = False
        spawn = multiprocessing.get_context("spawn")
        ready, self.stop = spawn.Event(), spawn.Event()
        self.router = spawn.Process(target=run_router, args=(router_path, entries, ready, self.stop))
        self.router.start()
        if not ready.wait(30):
            raise RuntimeError(f"{setup}: the router did not start")
        self.robot = zenoh.open(client(setup, self.endpoint, certs / "robot" / "motion"))
        self.learner = zenoh.open(client(setup, self.endpoint, certs / "pc"))
        block = zenoh.CongestionControl.BLOCK
        done_publisher = self.robot.declare_publisher(DONE, congestion_control=block)
        self.robot.declare_subscriber(ACTION, lambda sample: done_publisher.put(sample.payload))
        self.arrived = threading.Event()
        self.learner.declare_subscriber(DONE, lambda sample: self.arrived.set())
        self.publisher = self.learner.declare_publisher(ACTION, congestion_control=block)
        deadline = time.monotonic() + 10
        while not self.arrived.is_set():  # routes up
            if time.monotonic() > deadline:
                raise RuntimeError(f"{setup}: no done report came back")
            self.publisher.put(PAYLOAD)
            self.arrived.wait(0.1)
        self.rtt_us: list[float] = []
        self.open_ms: list[float] = []

    def round_trips(self, count: int) -> None:
        for _ in range(count):
            self.arrived.clear()
            started = time.perf_counter()
            self.publisher.put(PAYLOAD)
            if not self.arrived.wait(5):
                raise RuntimeError(f"{self.setup}: a round trip took more than 5 s")
            self.rtt_us.append((time.perf_counter() - started) * 1e6)

    def open_client(self) -> None:
        started = time.perf_counter()
        session = zenoh.open(client(self.setup, self.endpoint, self.certs / "pc"))
        self.open_ms.append((time.perf_counter() - started) * 1e3)
        session.close()

    def close(self) -> None:
        self.learner.close()
        self.robot.close()
        self.stop.set()
        self.router.join(30)

    def figures(self) -> dict[str, float]:
        return {
            "open_ms_median": statistics.median(self.open_ms),
            "open_ms_p99": percentile(self.open_ms, 99),
            "rtt_us_median": statistics.median(self.rtt_us),
            "rtt_us_p99": percentile(self.rtt_us, 99),
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--round-trips", type=int, default=2000)
    parser.add_argument("--opens", type=int, default=20)
    args = parser.parse_args(argv)
    print(machine_line("eclipse-zenoh", "cryptography"))
    print(f"method: {args.round_trips} round trips and {args.opens} client opens per set-up (see --help)")
    with tempfile.TemporaryDirectory() as folder:
        certs = Path(folder) / "certs"
        make_certificates(certs, robot=ROBOT, robot_hosts=[], pc_hosts=[], days=1)
        links = [Link(setup, certs) for setup in ("tcp", "tls", "tls+acl")]
        try:
            for _ in range(ROUNDS):
                for link in links:
                    link.round_trips(args.round_trips // ROUNDS)
                    for _ in range(max(1, args.opens // ROUNDS)):
                        link.open_client()
            results = {link.setup: link.figures() for link in links}
        finally:
            for link in links:
                link.close()
    base = results["tcp"]["rtt_us_median"]
    print(f"{'set-up':10} {'open ms':>9} {'p99':>7} {'RTT us':>8} {'p99':>7} {'RTT vs tcp':>11}")
    for setup, figures in results.items():
        print(
            f"{setup:10} {figures['open_ms_median']:9.2f} {figures['open_ms_p99']:7.2f} "
            f"{figures['rtt_us_median']:8.0f} {figures['rtt_us_p99']:7.0f} {figures['rtt_us_median'] / base:10.2f}x"
        )
    print(json.dumps(results))

    return 0


if __name__ == "__main__":
    sys.exit(main())
