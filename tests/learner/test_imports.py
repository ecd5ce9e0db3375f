"""Layering: the pure cycle loads no bus and no service; a sensor's or an actuator's service module loads
no learner and no simulated participant (checked in a fresh interpreter's ``sys.modules``)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.process


def modules_after_import(module: str) -> set[str]:
    code = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    return set(json.loads(result.stdout))


def test_the_cycle_imports_no_zenoh_and_no_service() -> None:
    loaded = modules_after_import("services.learner.cycle")
    assert "zenoh" not in loaded and "protocol.bus" not in loaded
    service_modules = {m for m in loaded if m.startswith("services.") and not m.startswith("services.learner")}
    assert service_modules == set()
    assert "services.learner.service" not in loaded


#: no learner and no simulated participant, not even their settings: the whole Config that composes
#: them (services/config.py) is loaded by the entry points alone, not by a service's code
FORBIDDEN = ("services.learner", "services.participant", "services.config")


@pytest.mark.parametrize("service", ["audio", "range", "vision", "motion", "voice"])
def test_a_sensor_or_actuator_process_loads_no_learner_and_no_participant(service: str) -> None:
    loaded = modules_after_import(f"services.{service}.__main__")
    assert f"services.{service}.__main__" in loaded and "zenoh" in loaded  # it is a bus process
    assert sorted(m for m in loaded if m.startswith(FORBIDDEN)) == []


@pytest.mark.parametrize("module", ["services.learner.service", "services.audio.__main__"])
def test_no_service_maps_openssl(module: str) -> None:
    """The catalogue's digest uses CPython's own SHA-256: hashlib's ``_hashlib`` maps libcrypto (3.4 MiB of RSS)."""
    assert "_hashlib" not in modules_after_import(module)
