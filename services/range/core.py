"""range's pure core: a sense request in, a DistanceReading out, through a DistanceSensor back-end."""

from __future__ import annotations

from protocol.messages import DistanceReading
from services.common.sensor_service import SensorCore
from services.common.sensors import DistanceSensor


class RangeCore(SensorCore):
    service = "range"
    sensor = "distance"
    backend: DistanceSensor

    def read(self, step: int, timeout: float) -> float | None:
        return self.backend.distance_cm(step, timeout)

    def reading(self, step: int, value: float | None) -> DistanceReading:
        return DistanceReading(robot=self.robot, step=step, cm=None if value is None else float(value))
