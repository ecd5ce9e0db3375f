"""The layering contracts of make lint (import-linter, [tool.importlinter] in pyproject.toml) hold, and
refuse a wrong import: a copy of the tree with one service importing another fails, naming the import."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from services.testing import ROOT

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint(tree: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", "--config", str(tree / "pyproject.toml")],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.process
def test_the_tree_keeps_its_contracts_and_a_service_importing_another_breaks_one(tmp_path: Path) -> None:
    for part in ("protocol", "services", "deploy"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    kept = lint(tmp_path)
    assert kept.returncode == 0, kept.stdout + kept.stderr
    assert "Contracts: 4 kept, 0 broken." in kept.stdout
    voice = tmp_path / "services" / "voice" / "core.py"
    voice.write_text(voice.read_text() + "\nfrom services.learner import scoring  # noqa: E402\n")
    catalogue = tmp_path / "protocol" / "catalogue.py"
    catalogue.write_text(catalogue.read_text() + "\nfrom deploy import packaged  # noqa: E402\n")
    broken = lint(tmp_path)
    assert broken.returncode == 1
    assert "each service meets the others only on the bus BROKEN" in broken.stdout
    assert "services.voice.core -> services.learner.scoring" in broken.stdout
    assert "protocol/ imports no service and no deploy data BROKEN" in broken.stdout
    assert "protocol.catalogue -> deploy" in broken.stdout
