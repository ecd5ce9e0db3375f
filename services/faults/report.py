"""What one fault scenario did and measured, for ``manami faults`` to print."""

from __future__ import annotations

import msgspec


class FaultReport(msgspec.Struct, frozen=True, kw_only=True):
    name: str
    faults_injected: int
    steps_completed: int
    steps_lost: int
    steps_duplicated: int
    bad_inputs_tried: int
    bad_inputs_rejected: int
    recovery_seconds: list[float]
    notes: str
