"""``manami status [SERVICE...]``: ask services what they received and dropped (their status queryable).

``manami status --all``: every robot alive on the network, one row each (``robot_rows``): the
services whose liveliness tokens are up, and from its learner the step, the algorithm, the steps
marked degraded and how often a service came back.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import msgspec

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode_json
from protocol.messages import ServiceStatus
from services.tools.common import add_bus_arguments, tool_config


class RobotRow(msgspec.Struct, frozen=True, kw_only=True):
    """One robot as ``manami status --all`` sees it; learner fields are empty when no learner answered."""

    robot: str
    alive: tuple[str, ...]  # the services whose liveliness tokens are up
    step: int | None = None
    algorithm: str = ""
    degraded: int = 0
    restarts: int = 0
    dropped: int = 0  # bad payloads dropped, summed over the services that answered


def robot_rows(session: Any, timeout: float) -> list[RobotRow]:
    """Every robot with a service alive on the bus, by robot id (a liveliness get, then one status get)."""
    alive: dict[str, set[str]] = {}
    for reply in session.liveliness().get(f"{keys.ROOT}/*/*/alive", timeout=timeout):
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            alive.setdefault(keys.robot_of_key(key), set()).add(keys.service_of_key(key))
    statuses: dict[str, list[ServiceStatus]] = {}
    for reply in session.get(f"{keys.ROOT}/*/*/status", timeout=timeout):
        if reply.ok is None:
            continue
        try:
            status = decode_checked(reply.ok.payload.to_bytes(), ServiceStatus)
        except BadPayload:
            continue
        statuses.setdefault(status.robot, []).append(status)
    rows = []
    for robot in sorted(alive):
        answered = statuses.get(robot, [])
        learner = next((s for s in answered if s.service == "learner"), None)
        rows.append(RobotRow(
            robot=robot, alive=tuple(sorted(alive[robot])), dropped=sum(sum(s.dropped.values()) for s in answered),
            **({} if learner is None else {"step": learner.step, "algorithm": learner.algorithm,
                                          "degraded": learner.degraded, "restarts": learner.restarts}),
        ))
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to ask (default: all)")
    add_bus_arguments(parser)
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers (default 2)")
    parser.add_argument("--all", action="store_true", help="every robot alive on the network, one JSON line each")


def run(args: argparse.Namespace) -> int:
    from protocol.bus import open_session

    config = tool_config(args)
    if args.all:
        with open_session(config.bus) as session:
            rows = robot_rows(session, args.timeout)
        for row in rows:
            sys.stdout.buffer.write(encode_json(row) + b"\n")
        sys.stdout.flush()
        if not rows:
            print("manami status: no robot is alive on the bus", file=sys.stderr)
        return 0 if rows else 1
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
