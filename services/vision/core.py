"""vision's pure core: a sense request in, an EmotionReading out, through an EmotionSensor back-end."""

from __future__ import annotations

from typing import Any

from protocol.messages import Emotion, EmotionReading
from services.common.sensor_service import SensorCore
from services.common.sensors import EmotionSensor


class VisionCore(SensorCore):
    service = "vision"
    sensor = "emotion"
    backend: EmotionSensor

    def read(self, step: int, timeout: float) -> Emotion | None:
        return self.backend.emotion(step, timeout)

    def valid(self, value: Any) -> bool:
        return isinstance(value, str) and value in Emotion._value2member_map_

    def reading(self, step: int, value: Emotion | None) -> EmotionReading:
        return EmotionReading(robot=self.robot, step=step, emotion=None if value is None else Emotion(value))
