"""``manami status [SERVICE...]``: ask services what they received and dropped (their status queryable)."""

from __future__ import annotations

import argparse
import sys

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode_json
from protocol.messages import ServiceStatus
from services.tools.common import add_bus_arguments, tool_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to ask (default: all)")
    add_bus_arguments(parser)
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers (default 2)")


def run(args: argparse.Namespace) -> int:
    from protocol.bus import open_session

    config = tool_config(args)
    wanted = args.services or list(keys.PUBLISHERS)
    answered: set[str] = set()
    with open_session(config.bus) as session:
        for service in wanted:
            for reply in session.get(keys.status(config.robot, service), timeout=args.timeout):
                if reply.ok is None:
                    continue
                try:
                    status = decode_checked(reply.ok.payload.to_bytes(), ServiceStatus)
                except BadPayload as exc:
                    print(f"manami status: {service}: bad answer: {exc}", file=sys.stderr)
                    continue
                answered.add(status.service)
                sys.stdout.buffer.write(encode_json(status) + b"\n")
    sys.stdout.flush()
    missing = [s for s in args.services if s not in answered]
    if missing:
        print(f"manami status: no answer from {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0
