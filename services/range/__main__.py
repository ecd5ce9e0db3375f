"""``python -m services.range`` (or ``manami run range``): the distance service."""

from __future__ import annotations

import threading

from services.common.config import Config
from services.common.sensor_service import run_sensor_service
from services.common.service import end_process, service_main
from services.range.backends import BACKENDS
from services.range.core import RangeCore


def main(config: Config, stop: threading.Event) -> int:
    return run_sensor_service(config, stop, RangeCore, BACKENDS)


if __name__ == "__main__":
    end_process(service_main("range", main))
