"""deploy/setup-dev.sh run for real with its outside world stubbed (dpkg-query finds nothing installed,
apt-get and uv record what they are asked): `make demo`'s run (no extras) installs no Debian package
and so needs no root; the test set's says it needs root, and why, before apt-get."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from services.testing import ROOT

pytestmark = pytest.mark.process

UV_VERSION = next(
    line.split("==")[1].split()[0]
    for line in (ROOT / "deploy" / "uv-requirements.txt").read_text().splitlines()
    if line.startswith("uv==")
)


def stub(path: Path, body: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)


@pytest.mark.parametrize(("extras", "apt"), [("", False), ("dev,robot", True)])
def test_the_demo_installs_no_debian_package_and_the_test_set_says_why_it_needs_root(
    tmp_path: Path, extras: str, apt: bool
) -> None:
    calls = tmp_path / "calls"
    stub(tmp_path / "bin" / "dpkg-query", "exit 1")  # nothing is installed
    stub(tmp_path / "bin" / "apt-get", f'echo "apt-get $*" >> {calls}')
    stub(tmp_path / "bin" / "sudo", 'exec "$@"')
    venv = tmp_path / "venv"
    stub(venv / "bin" / "python", "exit 0")  # Python 3.11 or newer, its venv there already
    stub(venv / "bin" / "uv", f'[ "$1" = --version ] && echo "uv {UV_VERSION}" && exit 0; echo "uv $*" >> {calls}')
    result = subprocess.run(
        ["bash", "deploy/setup-dev.sh", str(venv / "bin" / "python"), str(venv), extras],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, "PATH": f"{tmp_path / 'bin'}:{os.environ['PATH']}"},
    )
    assert result.returncode == 0, result.stdout + result.stderr
    asked = calls.read_text().splitlines()
    assert asked[-1].startswith("uv sync --locked --quiet")  # manami itself, from the lock, either way
    if not apt:
        assert not [line for line in asked if line.startswith("apt-get")]
        assert "Debian" not in result.stdout
        return
    (said,) = [line for line in result.stdout.splitlines() if "Debian packages" in line]
    assert said.startswith("setup: installing the Debian packages the tests need, with apt-get (as root")
    assert "deploy/apt-packages.txt says what each is for" in said and "chromium" in said
    assert asked[0] == "apt-get update -qq" and asked[1].startswith("apt-get install -y -qq --no-install-recommends")
