"""``python -m services.audio`` (or ``manami run audio``): the talk-length service."""

from __future__ import annotations

import threading

from services.audio.backends import BACKENDS
from services.audio.core import AudioCore
from services.common.config import RobotConfig
from services.common.sensor_service import run_sensor_service
from services.common.service import end_process


def main(config: RobotConfig, stop: threading.Event) -> int:
    return run_sensor_service(config, stop, AudioCore, BACKENDS)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.audio is an entry point, manami run audio's

    end_process(service_main("audio", main))
