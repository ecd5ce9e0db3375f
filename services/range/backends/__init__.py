"""range back-ends, chosen by ``[range] backend`` or ``$MANAMI_RANGE_BACKEND`` (default ``simulated``)."""

BACKENDS: dict[str, str] = {
    "simulated": "services.range.backends.simulated:SimulatedDistanceSensor",
    "hardware": "services.range.backends.hardware:HCSR04Sensor",
    "browser": "services.range.backends.browser:BrowserDistanceSensor",
}
