"""``python -m services.voice`` (or ``manami run voice``): the speaker service."""

from __future__ import annotations

import threading

from services.common.actuator_service import run_actuator_service
from services.common.config import Config
from services.common.service import end_process, service_main
from services.voice.backends import BACKENDS
from services.voice.core import VoiceCore


def main(config: Config, stop: threading.Event) -> int:
    return run_actuator_service(config, stop, VoiceCore, BACKENDS)


if __name__ == "__main__":
    end_process(service_main("voice", main))
