"""The wheel is the package: built, installed into a fresh venv outside the checkout, it runs from an empty folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from protocol.messages import StepRecord
from protocol.steplog import read_steps
from services.up.processes import free_port

ROOT = Path(__file__).resolve().parents[2]

#: builds the wheel and installs the locked dependencies into a fresh venv: 20-60 s, more on a cold pip cache
pytestmark = [pytest.mark.slow, pytest.mark.process, pytest.mark.timeout(300)]


def _run(argv: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    completed = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert completed.returncode == 0, f"{argv} exited {completed.returncode}:\n{completed.stdout}\n{completed.stderr}"
    return completed


def _steps(folder: Path) -> list[StepRecord]:
    logs = sorted(folder.rglob("steps*.jsonl"))
    assert logs, f"no step log under {folder}"
    return [record for log in logs for record in read_steps(log)]


def test_the_wheel_installed_elsewhere_runs_sim_and_up_from_an_empty_folder(tmp_path: Path) -> None:
    # no checkout on the path and no override: the catalogue and the zenoh configs must come from the wheel
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MANAMI", "PYTHON", "VIRTUAL_ENV"))}
    # built from a copy: setuptools leaves build/ in the tree it builds, and a stale one could ship old files
    source = tmp_path / "source"
    shutil.copytree(
        ROOT,
        source,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "data", "state", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis"
        ),
    )
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            # the locked setuptools of this venv, as the image builds it (no newer one fetched into a build env)
            "--no-build-isolation",
            "--disable-pip-version-check",
            "-q",
            str(source),
            "-w",
            str(wheels),
        ],
        cwd=tmp_path,
        env=env,
    )
    (wheel,) = wheels.glob("manami-*.whl")

    fresh = tmp_path / "fresh-venv"
    # no pip of its own (ensurepip took 5 s of CPU): this venv's pip installs into it (--python)
    venv.EnvBuilder().create(fresh)
    python = fresh / "bin" / "python"
    # the dependencies are the lock's, each checked against its hash (as the image installs them), then the wheel
    requirements = tmp_path / "requirements.txt"
    uv = str(Path(sys.executable).with_name("uv"))
    export = [
        uv,
        "export",
        "--frozen",
        "--no-dev",
        "--no-emit-project",
        "--no-header",
        "--quiet",
        "-o",
        str(requirements),
    ]
    _run(export, cwd=ROOT, env=env)
    pip_for_fresh = [sys.executable, "-m", "pip", "--python", str(python), "--disable-pip-version-check"]
    pip = [*pip_for_fresh, "install", "-q", "--no-deps"]
    _run([*pip, "--require-hashes", "-r", str(requirements)], cwd=tmp_path, env=env)
    _run([*pip, str(wheel)], cwd=tmp_path, env=env)
    _run([*pip_for_fresh, "check"], cwd=tmp_path, env=env)
    manami = str(fresh / "bin" / "manami")

    where = _run(
        [str(python), "-c", "import deploy, protocol; print(deploy.__file__, protocol.__file__)"], cwd=tmp_path, env=env
    ).stdout
    assert str(ROOT) not in where and str(fresh) in where
    # the models the wheel ships as package data are the pinned files (onnxruntime and LiteRT are not needed to
    # check them), each with its licence beside it
    models = (
        "from services.audio.vad import SILERO_VAD; from services.vision.faces import YUNET_MODEL;"
        " from services.vision.backends.light import FER_MODEL;"
        " print(SILERO_VAD.verified()); print(YUNET_MODEL.verified()); print(FER_MODEL.verified())"
    )
    paths = [Path(p) for p in _run([str(python), "-c", models], cwd=tmp_path, env=env).stdout.split()]
    assert [p.name for p in paths] == [
        "silero_vad_16k_op15.onnx",
        "face_detection_yunet_2023mar.onnx",
        "emotion_model_quantized.tflite",
    ]
    assert all(str(p).startswith(str(fresh)) for p in paths), paths
    licences = {p.name for path in paths for p in path.parent.glob("LICENSE-*")}
    assert licences == {"LICENSE-silero-vad", "LICENSE-yunet", "LICENSE-fer"}
    assert "Copyright (c) 2018 Justin Shenk" in (paths[2].parent / "LICENSE-fer").read_text()

    empty = tmp_path / "empty"
    empty.mkdir()
    sim = _run([manami, "sim", "--steps", "5", "--quiet", "--data", "sim-data"], cwd=empty, env=env)
    assert [r.step for r in _steps(empty / "sim-data")] == [1, 2, 3, 4, 5], sim.stdout

    port = free_port()
    up = _run(
        [manami, "up", "--steps", "5", "--data", "up-data", "--listen", f"tcp/127.0.0.1:{port}"],
        cwd=empty,
        env=env,
        timeout=180,
    )
    records = _steps(empty / "up-data")
    assert [r.step for r in records] == [1, 2, 3, 4, 5], up.stdout + up.stderr
    assert all(r.action for r in records)
