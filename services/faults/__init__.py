"""Fault scenarios run for real: real processes, real signals, real network namespaces.

Each scenario is a function ``(work_dir: Path, quick: bool) -> FaultReport`` in a module of its
own (or a list of them, a row each: the stranger's refused attempts); ``manami faults`` runs them
and prints one table, and tests/faults/ calls the same functions in quick mode and checks the figures.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

from services.faults.report import FaultReport

#: name -> "module:function"
SCENARIOS: dict[str, str] = {
    "learner-kill": "services.faults.learner_crash:run",
    "service-restart": "services.faults.service_restart:run",
    "service-hang": "services.faults.service_hang:run",
    "network-cut": "services.faults.network_cut:run",
    "hostile": "services.faults.hostile:run",
    "stranger": "services.faults.stranger:run",
}

Scenario = Callable[[Path, bool], FaultReport | list[FaultReport]]


def load(name: str) -> Scenario:
    """The scenario function registered as ``name``."""
    try:
        target = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"no fault scenario {name!r}; there are {', '.join(SCENARIOS)}") from None
    module, _, function = target.partition(":")
    scenario: Scenario = getattr(importlib.import_module(module), function)
    return scenario
