"""``manami run SERVICE``: run one service in this process (the same as ``python -m services.SERVICE``)."""

from __future__ import annotations

import argparse
import importlib

from types import ModuleType

from protocol.services import SERVICE_NAMES, service
from services.common.config import config_from_args
from services.common.service import add_service_arguments, run_main, service_overrides

SERVICES = SERVICE_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", choices=SERVICES, help="the service to run")
    add_service_arguments(parser)


def service_module(name: str) -> ModuleType:
    return importlib.import_module(f"{service(name).module}.__main__")


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args, service_overrides(args))
    return run_main(args.service, service_module(args.service).main, config)
