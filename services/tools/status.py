"""``manami status [SERVICE...]``: ask services what they received and dropped (their status queryable).

A table (rich) by default, refreshed every ``--watch`` seconds; ``--json`` gives one JSON line a
service instead. Gathering the answers (``gather``) and drawing them (``status_table``) are apart.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterable, Sequence
from typing import Any

from protocol import keys
from protocol.codec import BadPayload, decode_checked, encode_json
from protocol.messages import ServiceStatus
from services.tools.common import add_bus_arguments, tool_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to ask (default: all)")
    add_bus_arguments(parser)
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers (default 2)")
    parser.add_argument("--json", action="store_true", help="one JSON line a service instead of the table")
    parser.add_argument("--watch", type=float, nargs="?", const=2.0, metavar="SECONDS",
                        help="ask again every SECONDS (default 2) and redraw the table, until Ctrl-C")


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


def status_table(statuses: dict[str, ServiceStatus], robot: str, asked: Iterable[str]) -> Any:
    """The rich table of ``statuses``: a row a service asked, in the order asked; no answer said so."""
    from rich.table import Table

    table = Table(title=f"robot {robot}", title_justify="left")
    for column in ("service", "step", "received", "dropped", "stale", "failed"):
        table.add_column(column, justify="left" if column == "service" else "right")
    table.add_column("dropped per key")
    for service in asked:
        status = statuses.get(service)
        if status is None:
            table.add_row(service, "[dim]no answer[/dim]", "", "", "", "", "")
            continue
        dropped = sum(status.dropped.values())
        table.add_row(
            service, str(status.step), str(sum(status.received.values())),
            f"[red]{dropped}[/red]" if dropped else "0", str(status.stale),
            f"[red]{status.failed}[/red]" if status.failed else "0", _per_key(status.dropped, robot),
        )
    return table


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    from protocol.bus import open_session

    config = tool_config(args)
    asked = args.services or list(keys.PUBLISHERS)
    console = Console()
    with open_session(config.bus) as session:
        statuses = gather(session, config.robot, asked, args.timeout)
        if args.json:
            for service in asked:
                if service in statuses:
                    sys.stdout.buffer.write(encode_json(statuses[service]) + b"\n")
            sys.stdout.flush()
        elif args.watch:
            with Live(status_table(statuses, config.robot, asked), console=console, auto_refresh=False) as live:
                try:
                    while True:
                        time.sleep(args.watch)
                        statuses = gather(session, config.robot, asked, args.timeout)
                        live.update(status_table(statuses, config.robot, asked), refresh=True)
                except KeyboardInterrupt:
                    pass
            return 0
        else:
            console.print(status_table(statuses, config.robot, asked))
    missing = [s for s in args.services if s not in statuses]
    if missing:
        print(f"manami status: no answer from {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0
