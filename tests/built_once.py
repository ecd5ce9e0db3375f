"""A folder built once per test run and read by every xdist worker: a module fixture is per worker,
so a costly artefact (a study of real sessions) was built again by each worker that ran one of its tests."""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest


def built_once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """``<the run's temporary folder>/<name>``, made by ``build(folder)`` the first time a worker asks
    (the others wait on a lock, then read it). A build that failed leaves no mark: the next one starts over."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the workers' base folders are siblings in the run's own folder
    folder, built = base / name, base / f"{name}.built"
    with (base / f"{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not built.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(mode=0o700)  # as mktemp makes it: a study is private
            build(folder)
            built.touch()
    return folder
