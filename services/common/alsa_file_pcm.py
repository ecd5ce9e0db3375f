"""Sound devices backed by files, for machines without a sound card (tests, demos, CI).

ALSA's ``file`` plugin over a ``null`` slave gives a capture device that returns the bytes of a raw
file (then silence) and a playback device that writes what is played to a file. Reads and writes are
not clocked: they return at once. PortAudio and PyAudio see them as ordinary devices, so the real
microphone and speaker back-ends run unchanged.

Point ``ALSA_CONFIG_PATH`` at the result of :func:`alsa_config_path` (it keeps the system's
configuration and adds the devices) before the first PyAudio is made.
"""

from __future__ import annotations

import os
from pathlib import Path

SYSTEM_ALSA_CONF = Path("/usr/share/alsa/alsa.conf")


def _quoted(path: Path) -> str:
    text = str(path)
    if '"' in text or "\n" in text:
        raise ValueError(f"ALSA file device: path {text!r} cannot be written into an ALSA config")
    return f'"{text}"'


def write_file_pcm_config(
    config: Path, *, capture: Path, playback: Path, capture_name: str = "mic", playback_name: str = "speaker"
) -> Path:
    """Write an ALSA config defining ``capture_name`` (reads ``capture``, raw 16-bit samples in the
    stream's own format) and ``playback_name`` (writes what is played to ``playback``)."""
    config.write_text(
        f"pcm.{capture_name} {{\n"
        f'  type file\n  slave.pcm {{ type null }}\n  file "/dev/null"\n'
        f'  infile {_quoted(capture)}\n  format "raw"\n}}\n'
        f"pcm.{playback_name} {{\n"
        f"  type file\n  slave.pcm {{ type null }}\n"
        f'  file {_quoted(playback)}\n  format "raw"\n}}\n',
        encoding="utf-8",
    )
    return config


def alsa_config_path(config: Path) -> str:
    """The value for ``ALSA_CONFIG_PATH``: the system configuration, then ``config``."""
    return os.pathsep.join([str(SYSTEM_ALSA_CONF), str(config)])
