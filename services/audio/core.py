"""audio's pure core: a sense request in, a TalkReading out, through a TalkSensor back-end."""

from __future__ import annotations

from protocol.messages import TalkReading
from services.common.sensor_service import SensorCore
from services.common.sensors import TalkSensor


class AudioCore(SensorCore):
    service = "audio"
    sensor = "talk"
    backend: TalkSensor

    def read(self, step: int, timeout: float) -> float | None:
        return self.backend.talk_seconds(step, timeout)

    def reading(self, step: int, value: float | None) -> TalkReading:
        return TalkReading(robot=self.robot, step=step, seconds=None if value is None else float(value))
