"""audio: how long the person talked after an action (the paper's talk length, in 3 s windows)."""
