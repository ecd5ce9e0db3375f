"""``python -m services.voice`` (or ``manami run voice``): the speaker service."""

from __future__ import annotations

import threading

from services.common.actuator_service import run_actuator_service
from services.common.config import RobotConfig
from services.common.service import end_process
from services.voice.backends import BACKENDS
from services.voice.core import VoiceCore


def main(config: RobotConfig, stop: threading.Event) -> int:
    return run_actuator_service(config, stop, VoiceCore, BACKENDS)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.voice is an entry point, manami run voice's

    end_process(service_main("voice", main))
