"""Every tool's error names its real cause: a recording that is not there is named before any router
is looked for, and ``manami foxglove`` without ``--connect`` looks for this machine's router as every
bus tool does, and says so when there is none (not Zenoh's "No peer specified")."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from services.testing import ROOT
from services.up.processes import free_port

pytestmark = pytest.mark.process


def manami(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    nobody = f"tcp/127.0.0.1:{free_port()}"  # this machine's router would be here: none answers
    environment = {k: v for k, v in os.environ.items() if not k.startswith("MANAMI")}
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args, "--set", f'router.listen=["{nobody}"]'],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
        env=environment | {"PYTHONPATH": str(ROOT)},
    )


def test_replay_of_a_missing_recording_names_the_file_not_the_router(tmp_path: Path) -> None:
    result = manami(tmp_path, "replay", "missing.mcap")
    assert result.returncode == 2
    assert result.stderr == "manami replay: missing.mcap: cannot read the recording: No such file or directory\n"


def test_foxglove_without_connect_looks_for_the_local_router_as_the_other_tools_do(tmp_path: Path) -> None:
    result = manami(tmp_path, "foxglove", "--port", "0")
    assert result.returncode == 2
    (line,) = result.stderr.splitlines()
    assert line.startswith("manami foxglove: no --connect given and no router answers at tcp/127.0.0.1:"), line
    assert "No peer specified" not in result.stderr
