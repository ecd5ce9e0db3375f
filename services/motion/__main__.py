"""``python -m services.motion`` (or ``manami run motion``): the arm service."""

from __future__ import annotations

import threading

from services.common.actuator_service import run_actuator_service
from services.common.config import RobotConfig
from services.common.service import end_process
from services.motion.backends import BACKENDS
from services.motion.core import MotionCore


def main(config: RobotConfig, stop: threading.Event) -> int:
    return run_actuator_service(config, stop, MotionCore, BACKENDS)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.motion is an entry point, manami run motion's

    end_process(service_main("motion", main))
