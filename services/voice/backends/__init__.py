"""voice back-ends, chosen by ``[voice] backend`` or ``$MANAMI_VOICE_BACKEND`` (default ``simulated``)."""

BACKENDS: dict[str, str] = {
    "simulated": "services.voice.backends.simulated:SimulatedSpeaker",
    "hardware": "services.voice.backends.hardware:PyAudioSpeaker",
    "browser": "services.voice.backends.browser:BrowserSpeaker",
}
