"""A zenoh node in its own process, for the security tests: a router or a robot-side subscriber.

    python zenoh_node.py CONFIG.json5 [--tls-dir DIR] [--set KEY=JSON ...] [--subscribe KEYEXPR]
                         [--lifetime SECONDS]

Opens a session from the config file (as deployed) with the given entries inserted, then writes JSON
lines on stdout: {"event": "ready"}, one {"event": "sample", ...} per sample received, or
{"event": "error", "message": ...} (exit 3) when the session cannot open. It ends by itself when
stdin closes or after --lifetime seconds, whichever comes first.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import zenoh

from protocol.tls import TlsFiles, insert_entries, tls_config
from services.common.security import load_config

print_lock = threading.Lock()


def emit(**event: object) -> None:
    with print_lock:
        sys.stdout.write(json.dumps(event) + "\n")
        sys.stdout.flush()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("config")
    parser.add_argument("--tls-dir")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON")
    parser.add_argument("--subscribe")
    parser.add_argument("--lifetime", type=float, default=60.0)
    args = parser.parse_args()

    config = load_config(args.config)
    if args.tls_dir:
        insert_entries(config, tls_config(TlsFiles.from_dir(args.tls_dir)))
    insert_entries(config, {key: json.loads(value) for key, value in (s.split("=", 1) for s in args.set)})
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        emit(event="error", message=str(exc))
        return 3
    with session:
        if args.subscribe:
            session.declare_subscriber(
                args.subscribe,
                lambda sample: emit(
                    event="sample",
                    key=str(sample.key_expr),
                    kind=str(sample.kind),
                    payload=sample.payload.to_bytes().decode("utf-8", "replace"),
                ),
            )
        emit(event="ready", zid=str(session.info.zid()))
        stdin_closed = threading.Event()
        threading.Thread(target=lambda: (sys.stdin.read(), stdin_closed.set()), daemon=True).start()
        stdin_closed.wait(args.lifetime)
    return 0


if __name__ == "__main__":
    sys.exit(main())
