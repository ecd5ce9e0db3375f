"""vision back-ends, chosen by ``[vision] backend`` or ``$MANAMI_VISION_BACKEND`` (default ``simulated``)."""

BACKENDS: dict[str, str] = {
    "simulated": "services.vision.backends.simulated:SimulatedEmotionSensor",
    "hardware": "services.vision.backends.hardware:CameraEmotionSensor",
    "images": "services.vision.backends.imagefile:ImageFileEmotionSensor",
    "browser": "services.vision.backends.browser:BrowserEmotionSensor",
}
