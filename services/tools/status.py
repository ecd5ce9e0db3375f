"""``manami status [SERVICE...]``: ask services what they received and dropped (their status queryable).

A table (rich) by default, refreshed every ``--watch`` seconds; ``--json`` gives one JSON line a
service instead. Gathering the answers (``gather``) and drawing them (``status_table``) are apart.

``manami status --all``: every robot alive on the network, a row each (``robot_rows``, drawn by
``robots_table``; ``--json``: one JSON line each): from its learner the step, the algorithm, the
steps marked degraded and how often a service came back; the bad payloads its services dropped; the
services whose liveliness tokens are up. ``--watch`` redraws either table.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Container, Iterable, Sequence
from typing import Any

import msgspec

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode_json
from protocol.messages import ServiceStatus
from protocol.services import STEP_SERVICES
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
            robot = keys.robot_of_key(key)
            if robot:  # a token whose robot segment is no robot id is no robot
                alive.setdefault(robot, set()).add(keys.service_of_key(key))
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
        row = RobotRow(
            robot=robot,
            alive=tuple(sorted(alive[robot])),
            dropped=sum(sum(s.dropped.values()) for s in answered),
        )
        if learner is not None:
            row = msgspec.structs.replace(
                row,
                step=learner.step,
                algorithm=learner.algorithm,
                degraded=learner.degraded,
                restarts=learner.restarts,
            )
        rows.append(row)
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to ask (default: all)")
    add_bus_arguments(parser)
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers (default 2)")
    parser.add_argument("--json", action="store_true", help="one JSON line a service instead of the table")
    parser.add_argument(
        "--watch",
        type=float,
        nargs="?",
        const=2.0,
        metavar="SECONDS",
        help="ask again every SECONDS (default 2) and redraw the table, until Ctrl-C",
    )
    parser.add_argument(
        "--all", action="store_true", help="every robot alive on the network, a row each (--json: a JSON line each)"
    )


def gather(session: Any, robot: str, services: Sequence[str], timeout: float) -> dict[str, ServiceStatus]:
    """Each service's answer to a get on its status key (a service that does not answer is absent)."""
    answered: dict[str, ServiceStatus] = {}
    for service in services:
        for reply in session.get(keys.status(robot, service), timeout=timeout):
            if reply.ok is None:
                continue
            try:
                status = decode_checked(reply.ok.payload.to_bytes(), ServiceStatus)
            except BadPayload as exc:
                print(f"manami status: {service}: bad answer: {exc}", file=sys.stderr)
                continue
            answered[status.service] = status
    return answered


def _per_key(counts: dict[str, int], robot: str) -> str:
    prefix = f"manami/{robot}/"
    return ", ".join(f"{key.removeprefix(prefix)} {n}" for key, n in sorted(counts.items()) if n) or "-"


def status_table(
    statuses: dict[str, ServiceStatus], robot: str, asked: Iterable[str], running: Container[str] | None = None
) -> Any:
    """The rich table of ``statuses``: a row a service asked, in the order asked; no answer said so.

    ``running``: the services whose liveliness token is up; one that did not answer and has none is
    "not running" (no web service with the simulated body), not a service that fails to answer."""
    from rich.table import Table

    table = Table(title=f"robot {robot}", title_justify="left")
    for column in ("service", "step", "received", "dropped", "stale", "failed"):
        table.add_column(column, justify="left" if column == "service" else "right")
    table.add_column("dropped per key")
    for service in asked:
        status = statuses.get(service)
        if status is None:
            why = "no answer" if running is None or service in running else "not running"
            table.add_row(service, f"[dim]{why}[/dim]", "", "", "", "", "")
            continue
        dropped = sum(status.dropped.values())
        table.add_row(
            service,
            str(status.step),
            str(sum(status.received.values())),
            f"[red]{dropped}[/red]" if dropped else "0",
            str(status.stale),
            f"[red]{status.failed}[/red]" if status.failed else "0",
            _per_key(status.dropped, robot),
        )
    return table


#: the services a robot that learns has, whose tokens missing ``robots_table`` names
EXPECTED = (*STEP_SERVICES, "learner")


def robots_table(rows: Sequence[RobotRow]) -> Any:
    """The rich table of ``robot_rows``: a row a robot, which fits 80 columns. ``missing``: which of a
    step's services and the learner have no token up (``--json`` lists the services alive)."""
    from rich.table import Table

    table = Table(title=f"{len(rows)} robot{'' if len(rows) == 1 else 's'} on the network", title_justify="left")
    for column in ("robot", "step", "algorithm", "degraded", "restarts", "dropped"):
        table.add_column(column, justify="left" if column in ("robot", "algorithm") else "right")
    table.add_column("missing")
    for row in rows:
        learner = (
            ("-", "", "", "")  # no learner answered: "missing" says whether its token is up
            if row.step is None
            else (str(row.step), row.algorithm, _count(row.degraded, "yellow"), _count(row.restarts, "yellow"))
        )
        missing = ", ".join(s for s in EXPECTED if s not in row.alive)
        table.add_row(row.robot, *learner, _count(row.dropped, "red"), f"[red]{missing}[/red]" if missing else "-")
    return table


def _count(count: int, colour: str) -> str:
    return f"[{colour}]{count}[/{colour}]" if count else "0"


def _watch(console: Any, draw: Callable[[], Any], seconds: float) -> None:
    """Draw ``draw()`` every ``seconds`` in place, until Ctrl-C."""
    from rich.live import Live

    with Live(draw(), console=console, auto_refresh=False) as live:
        try:
            while True:
                time.sleep(seconds)
                live.update(draw(), refresh=True)
        except KeyboardInterrupt:
            pass


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from protocol.bus import AliveServices, open_session

    config = tool_config(args)
    console = Console()
    if args.all:
        with open_session(config.bus) as session:
            if args.watch and not args.json:  # --json prints once
                _watch(console, lambda: robots_table(robot_rows(session, args.timeout)), args.watch)
                return 0
            rows = robot_rows(session, args.timeout)
        if args.json:
            for row in rows:
                sys.stdout.buffer.write(encode_json(row) + b"\n")
            sys.stdout.flush()
        elif rows:
            console.print(robots_table(rows))
        if not rows:
            print("manami status: no robot is alive on the bus", file=sys.stderr)
        return 0 if rows else 1
    asked = args.services or list(keys.PUBLISHERS)
    with open_session(config.bus) as session:
        running = AliveServices(session, config.robot)  # its tokens' history is in by the time gather is done
        if args.watch and not args.json:  # --json prints once
            _watch(
                console,
                lambda: status_table(gather(session, config.robot, asked, args.timeout), config.robot, asked, running),
                args.watch,
            )
            return 0
        statuses = gather(session, config.robot, asked, args.timeout)
    if args.json:
        for service in asked:
            if service in statuses:
                sys.stdout.buffer.write(encode_json(statuses[service]) + b"\n")
        sys.stdout.flush()
    else:
        console.print(status_table(statuses, config.robot, asked, running))
    missing = [s for s in args.services if s not in statuses]
    if missing:
        print(f"manami status: no answer from {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0
