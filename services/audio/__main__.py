"""``python -m services.audio`` (or ``manami run audio``): the talk-length service."""

from __future__ import annotations

import threading

from services.audio.backends import BACKENDS
from services.audio.core import AudioCore
from services.common.config import Config
from services.common.sensor_service import run_sensor_service
from services.common.service import end_process, service_main


def main(config: Config, stop: threading.Event) -> int:
    return run_sensor_service(config, stop, AudioCore, BACKENDS)


if __name__ == "__main__":
    end_process(service_main("audio", main))
