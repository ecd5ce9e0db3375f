"""``python -m services.range`` (or ``manami run range``): the distance service."""

from __future__ import annotations

import threading

from services.common.config import RobotConfig
from services.common.sensor_service import run_sensor_service
from services.common.service import end_process
from services.range.backends import BACKENDS
from services.range.core import RangeCore


def main(config: RobotConfig, stop: threading.Event) -> int:
    return run_sensor_service(config, stop, RangeCore, BACKENDS)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.range is an entry point, manami run range's

    end_process(service_main("range", main))
