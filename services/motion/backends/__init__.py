"""motion back-ends, chosen by ``[motion] backend`` or ``$MANAMI_MOTION_BACKEND`` (default ``simulated``)."""

BACKENDS: dict[str, str] = {
    "simulated": "services.motion.backends.simulated:SimulatedArms",
    "hardware": "services.motion.backends.hardware:ServoArms",
    "browser": "services.motion.backends.browser:BrowserArms",
}
