"""``python -m services.motion`` (or ``manami run motion``): the arm service."""

from __future__ import annotations

import threading

from services.common.actuator_service import run_actuator_service
from services.common.config import Config
from services.common.service import end_process, service_main
from services.motion.backends import BACKENDS
from services.motion.core import MotionCore


def main(config: Config, stop: threading.Event) -> int:
    return run_actuator_service(config, stop, MotionCore, BACKENDS)


if __name__ == "__main__":
    end_process(service_main("motion", main))
