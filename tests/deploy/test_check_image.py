"""The fast parts of deploy/check-image.sh (the image check itself takes many minutes: `make image`):
the script parses and passes shellcheck, refuses bad arguments before touching anything, the
simulated compose override it runs validates on top of docker-compose.yml, and the probe it runs in
the image reads the astronaut's smile with the real light model."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import yaml
from skimage import data

from services.cli import build_parser

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "deploy" / "check-image.sh"
SIM = ROOT / "deploy" / "docker" / "compose.sim.yml"
PROBE = ROOT / "deploy" / "docker" / "check_image_probe.py"
BACKEND_SERVICES = ("audio", "range", "vision", "motion", "voice")


@pytest.mark.process
def test_the_script_parses():
    result = subprocess.run(["bash", "-n", str(SCRIPT)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck (deploy/apt-packages.txt)")
@pytest.mark.process
def test_the_script_passes_shellcheck():
    result = subprocess.run(["shellcheck", str(SCRIPT)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--arch", "riscv64"], "riscv64"),
        (["--arch", "amd64,i386"], "i386"),
        (["--steps", "0"], "--steps: 0"),
        (["--steps", "five"], "--steps: five"),
        (["--vision-timeout", "-1"], "--vision-timeout: -1"),
        (["--colour"], "--colour"),
    ],
)
@pytest.mark.process
def test_bad_arguments_are_refused_before_anything_is_done(argv, named, tmp_path):
    out = tmp_path / "out"
    result = subprocess.run(
        ["bash", str(SCRIPT), *argv],
        capture_output=True,
        text=True,
        timeout=30,
        env={"PATH": "/usr/bin:/bin", "MANAMI_CHECK_OUT": str(out)},
    )
    assert result.returncode == 2
    assert named in result.stderr
    assert not out.exists()


@pytest.mark.process
def test_help_says_how_to_run_it():
    result = subprocess.run(["bash", str(SCRIPT), "--help"], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0
    assert "deploy/check-image.sh [--arch amd64,arm64] [--steps 5]" in result.stdout


@pytest.fixture(scope="module")
def simulated_robot() -> dict:
    if shutil.which("docker-compose") is None:
        pytest.skip("docker-compose (deploy/apt-packages.txt)")
    env = {
        "PATH": "/usr/bin:/bin",
        "MANAMI_IMAGE": "localhost/manami:arm64",
        "MANAMI_STATE": "/tmp/state",
        "MANAMI_PORT": "17447",
        "MANAMI_ROBOT": "check-arm64",
        "MANAMI_STEPS": "7",
        "MANAMI_CERTS": "/tmp/certs",
    }
    files = ["-f", str(ROOT / "docker-compose.yml"), "-f", str(SIM)]
    validated = subprocess.run(
        ["docker-compose", *files, "config", "-q"], capture_output=True, text=True, timeout=60, cwd=ROOT, env=env
    )
    assert validated.returncode == 0, validated.stderr
    merged = subprocess.run(
        ["docker-compose", *files, "config"], capture_output=True, text=True, timeout=60, cwd=ROOT, env=env
    )
    assert merged.returncode == 0, merged.stderr
    return {
        name: service
        for name, service in yaml.safe_load(merged.stdout)["services"].items()
        if not service.get("profiles")
    }


@pytest.mark.process
def test_the_simulated_robot_is_the_robot_with_a_participant(simulated_robot):
    assert set(simulated_robot) == {"router", *BACKEND_SERVICES, "learner", "participant"}
    for name, service in simulated_robot.items():
        assert service["image"] == "localhost/manami:arm64"
        assert service["init"] is True  # a crash ends the container (under qemu-user too), never hangs it
        assert "/tmp/state:/var/lib/manami:rw" in service["volumes"]
        # the run's own identities, over mutual TLS as the robot runs (the robot's own folder replaced)
        assert [v for v in service["volumes"] if v.endswith(":/etc/manami/tls:ro")] == [
            "/tmp/certs/robot:/etc/manami/tls:ro"
        ]
        assert all(device.startswith("/dev/null:") for device in service.get("devices", [])), name
        environment = service["environment"]
        assert environment["MANAMI_CONFIG"] == "/etc/manami/robot.toml"
        assert environment["MANAMI__ROBOT"] == "check-arm64"
        assert environment["MANAMI__BUS__CONNECT"] == '["tls/127.0.0.1:17447"]'
        for backend_service in BACKEND_SERVICES:
            assert environment[f"MANAMI__{backend_service.upper()}__BACKEND"] == "simulated"
            assert environment[f"MANAMI__{backend_service.upper()}__OPTIONS"] == "{}"
        args = build_parser().parse_args([str(part) for part in service["command"]])
        assert args.service == name
    assert simulated_robot["router"]["command"][3] == "tls/127.0.0.1:17447"
    learner = simulated_robot["learner"]
    assert learner["restart"] == "no"  # it ends after its steps; started again, it would take more
    assert learner["environment"]["MANAMI__LEARNER__STEPS"] == "7"
    assert "participant" in learner["environment"]["MANAMI__LEARNER__WAIT_FOR"]


def test_the_simulated_settings_load_into_the_robots_config(simulated_robot):
    """What the containers get: robot.toml with the override's environment gives simulated back-ends
    with no hardware options, the port and the steps."""
    from services.config import load_config

    environment = {name: str(value) for name, value in simulated_robot["learner"]["environment"].items()}
    config = load_config(ROOT / "deploy" / "robot.toml", environ=environment)
    for name in BACKEND_SERVICES:
        assert (config.service(name).backend, config.service(name).options) == ("simulated", {})
    assert config.bus.connect == ("tls/127.0.0.1:17447",)
    assert config.learner.steps == 7
    assert config.robot == "check-arm64"


@pytest.fixture(scope="module")
def astronaut(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("photos") / "astronaut.png"
    cv2.imwrite(str(path), data.astronaut()[:, :, ::-1])
    return path


@pytest.mark.parametrize("xnnpack", [True, False], ids=["xnnpack", "no-xnnpack"])
@pytest.mark.parametrize(("expected", "code"), [("happy", 0), ("sad", 1)])
@pytest.mark.process
def test_the_probe_reads_the_smile_and_fails_on_the_wrong_emotion(astronaut, xnnpack, expected, code):
    argv = [sys.executable, str(PROBE), "--expect", expected, "light", str(astronaut)]
    result = subprocess.run(
        argv + ([] if xnnpack else ["--no-xnnpack"]), capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert result.returncode == code, result.stdout + result.stderr
    assert f"light model ({'XNNPACK' if xnnpack else 'no XNNPACK'}, 1 thread(s)): happy" in result.stdout


@pytest.mark.process
def test_the_probe_checks_the_wheels_of_this_environment(tmp_path):
    """The same probe the image runs, on the development environment (which has the robot extra)."""
    env = {**os.environ, "DEEPFACE_HOME": str(tmp_path)}  # importing deepface makes its folders there
    result = subprocess.run(
        [sys.executable, str(PROBE), "wheels"], capture_output=True, text=True, timeout=180, cwd=ROOT, env=env
    )
    assert result.returncode == 0, result.stdout + result.stderr
    for wheel in ("opencv-contrib-python-headless", "onnxruntime", "ai-edge-litert", "deepface", "pyaudio"):
        assert f"wheel {wheel}: ok" in result.stdout
    assert "pip check: ok" in result.stdout
