"""The robot's voice files: ``<voices>/<action id>.wav``, made from the catalogue's words.

The paper's robot spoke with VOICEVOX; any WAV file can replace one made here. ``build_voices``
makes the missing ones with espeak-ng and leaves existing files alone (so recorded voices stay).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from protocol.catalogue import Catalogue, voice_file


@dataclass(frozen=True)
class VoicesBuilt:
    made: tuple[Path, ...]
    kept: tuple[Path, ...]


def build_voices(
    catalogue: Catalogue,
    voices_dir: str | os.PathLike[str],
    *,
    voice: str = "en-us",
    words_per_minute: int = 150,
    force: bool = False,
    espeak: str = "espeak-ng",
) -> VoicesBuilt:
    """Make a WAV file for every action whose file is missing (all of them with ``force``)."""
    program = shutil.which(espeak)
    if program is None:
        raise RuntimeError(f"{espeak} is not installed (Debian/Raspberry Pi OS: apt-get install espeak-ng)")
    folder = Path(voices_dir)
    folder.mkdir(parents=True, exist_ok=True)
    made, kept = [], []
    for action in catalogue.actions:
        target = voice_file(folder, action)
        if target.exists() and not force:
            kept.append(target)
            continue
        handle, temporary = tempfile.mkstemp(prefix=f".{action.id}.", suffix=".wav", dir=folder)
        os.close(handle)
        try:
            result = subprocess.run(
                [program, "-v", voice, "-s", str(words_per_minute), "-w", temporary, "--", action.words],
                capture_output=True,
                text=True,
                timeout=60,
            )
            if result.returncode != 0 or os.path.getsize(temporary) == 0:
                raise RuntimeError(f"{espeak} failed for action {action.id!r}: {result.stderr.strip()}")
            os.replace(temporary, target)
        finally:
            if os.path.exists(temporary):
                os.unlink(temporary)
        made.append(target)
    return VoicesBuilt(tuple(made), tuple(kept))
