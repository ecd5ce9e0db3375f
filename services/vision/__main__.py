"""``python -m services.vision`` (or ``manami run vision``): the facial-emotion service."""

from __future__ import annotations

import threading

from services.common.config import RobotConfig
from services.common.sensor_service import run_sensor_service
from services.common.service import end_process
from services.vision.backends import BACKENDS
from services.vision.core import VisionCore


def main(config: RobotConfig, stop: threading.Event) -> int:
    return run_sensor_service(config, stop, VisionCore, BACKENDS)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.vision is an entry point, manami run vision's

    end_process(service_main("vision", main))
