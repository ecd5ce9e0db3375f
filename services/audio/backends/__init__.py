"""audio back-ends, chosen by ``[audio] backend`` or ``$MANAMI_AUDIO_BACKEND`` (default ``simulated``)."""

BACKENDS: dict[str, str] = {
    "simulated": "services.audio.backends.simulated:SimulatedTalkSensor",
    "hardware": "services.audio.backends.hardware:PyAudioTalkSensor",
    "wav": "services.audio.backends.wavfile:WavFileTalkSensor",
    "browser": "services.audio.backends.browser:BrowserTalkSensor",
}
