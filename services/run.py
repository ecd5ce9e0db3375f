"""``manami run SERVICE``: run one service in this process (the same as ``python -m services.SERVICE``,
whose ``__main__`` calls ``service_main`` here: both load the whole ``Config``, services/config.py)."""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
from collections.abc import Callable
from types import ModuleType
from typing import Any

from protocol.services import SERVICE_NAMES, service
from services.common.service import CANNOT_START, PERMANENT, add_service_arguments, run_main, service_overrides
from services.config import Config, config_from_args

SERVICES = SERVICE_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", choices=SERVICES, help="the service to run")
    add_service_arguments(parser)


def service_module(name: str) -> ModuleType:
    return importlib.import_module(f"{service(name).module}.__main__")


#: flags of ``manami up`` that people give to one service, and what they are for a single service
UP_FLAGS = {
    "--paced": "`manami run participant --set participant.paced=true` (the simulated person's pace)",
    "--steps": "`--set learner.steps=N` (or `manami up --steps N`)",
    "--duration": "`--set learner.duration=SECONDS` (or `manami up --duration SECONDS`)",
    "--data": "`--set learner.data=DIR` (or `manami up --data DIR`)",
    "--algorithm": "`--set learner.algorithm=frac|q` (or `manami up --algorithm`)",
}


def unknown_argument_hint(args: argparse.Namespace, unknown: list[str]) -> str | None:
    """What to give instead of a ``manami up`` flag (``services.cli.parse`` asks)."""
    hints = [
        f"{flag} is a `manami up` flag; for one service: {UP_FLAGS[flag]}"
        for flag in (word.partition("=")[0] for word in unknown)
        if flag in UP_FLAGS
    ]
    return "\n".join(hints) or None


def alone_hint(service: str, config: Config) -> str | None:
    """A service given no endpoint to dial joins no router: it hears only who dials it. Say so, and
    where the router of this machine is when one is running."""
    from services.up.processes import connect_endpoint, local_router

    if service == "router" or config.bus.connect:
        return None
    here = local_router(config.router.listen[0])
    where = (
        f"a router is running on this machine: add --connect {here}"
        if here
        else f"this machine's router would be at {connect_endpoint(config.router.listen[0])} (router.listen), "
        "and none answers there now; `manami up` starts one, or give --connect ENDPOINT"
    )
    return (
        f"manami run {service}: no --connect (bus.connect is empty), so this {service} joins no router "
        f"and hears only processes that dial it; {where}"
    )


def run(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args, service_overrides(args))
    except PERMANENT as exc:  # a bad setting: a launcher must not start this service again
        print(f"manami {args.service}: {exc}", file=sys.stderr)
        return CANNOT_START
    hint = alone_hint(args.service, config)
    if hint:
        print(hint, file=sys.stderr, flush=True)
    return run_main(args.service, service_module(args.service).main, config)


def service_main(name: str, main: Callable[[Any, threading.Event], int], argv: list[str] | None = None) -> int:
    """``python -m services.<name>``: parse the shared flags, load the config, run ``main``."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", description=f"the manami {name} service")
    add_service_arguments(parser)
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args, service_overrides(args))
    except PERMANENT as exc:
        print(f"manami {name}: {exc}", file=sys.stderr)
        return CANNOT_START
    return run_main(name, main, config)
