"""The deployment files: the compose files validate, and every command in them and in the systemd
units is one the project really has (read from services/cli.py, not from a list kept here); the
Zenoh configs load and agree with the robot's config; the robot's config builds every back-end."""

import argparse
import functools
import json
import importlib
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import msgspec
import pytest
import yaml
import zenoh

from protocol.bus import BusSettings, resolved_mode
from services.cli import COMMANDS, build_parser
from services.common.backends import load_backend
from services.common.options import read_options

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILES = [ROOT / "docker-compose.yml", ROOT / "deploy" / "docker" / "compose.pc.yml"]
SYSTEMD = ROOT / "deploy" / "systemd"
#: TLS: each compose override and the file it goes on top of; each systemd drop-in and its unit
TLS_COMPOSE = {
    ROOT / "deploy" / "docker" / "compose.tls.yml": ROOT / "docker-compose.yml",
    ROOT / "deploy" / "docker" / "compose.pc-tls.yml": ROOT / "deploy" / "docker" / "compose.pc.yml",
}
TLS_DROP_INS = {"router.conf": "manami-router.service", "service.conf": "manami@.service"}
SERVICES = ("audio", "range", "vision", "learner", "motion", "voice")
#: the contract with the bus services: the hardware back-end of each service
HARDWARE = {
    "audio": "services.audio.backends.hardware:PyAudioTalkSensor",
    "range": "services.range.backends.hardware:HCSR04Sensor",
    "vision": "services.vision.backends.hardware:CameraEmotionSensor",
    "motion": "services.motion.backends.hardware:ServoArms",
    "voice": "services.voice.backends.hardware:PyAudioSpeaker",
}

needs_compose = pytest.mark.skipif(
    shutil.which("docker-compose") is None, reason="docker-compose (deploy/apt-packages.txt)"
)


def compose_config(*paths: Path) -> dict:
    files = [part for path in paths for part in ("-f", str(path))]
    result = subprocess.run(["docker-compose", *files, "config"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout)


def check_manami_command(argv: list[str], where: str) -> argparse.Namespace:
    """Parse ``manami ARGV`` with the real parser; a `run` command needs `manami run` (the bus services)."""
    if argv[0] == "run" and "run" not in COMMANDS:
        pytest.skip("`manami run` comes with the bus services (services/run.py), not merged on this branch")
    try:
        return build_parser().parse_args(argv)
    except SystemExit:
        pytest.fail(f"{where}: `manami {shlex.join(argv)}` is not a command manami has")


def compose_commands() -> list[tuple[str, str, list[str]]]:
    commands = []
    for path in COMPOSE_FILES:
        for name, service in yaml.safe_load(path.read_text())["services"].items():
            commands.append((path.name, name, [str(part) for part in service["command"]]))
    return commands


@needs_compose
@pytest.mark.parametrize("path", COMPOSE_FILES, ids=lambda p: p.name)
@pytest.mark.process
def test_compose_file_validates(path):
    result = subprocess.run(
        ["docker-compose", "-f", str(path), "config", "-q"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert result.returncode == 0, result.stderr
    assert "name" not in yaml.safe_load(path.read_text())  # Debian's docker-compose 1.29 rejects it


@needs_compose
@pytest.mark.process
def test_robot_compose_starts_a_router_and_the_six_services():
    services = compose_config(ROOT / "docker-compose.yml")["services"]
    started = {name for name, service in services.items() if not service.get("profiles")}
    assert started == {"router", *SERVICES}
    for name in started:
        service = services[name]
        assert service["restart"] == "unless-stopped"
        assert service["network_mode"] == "host"
        assert "/etc/manami/robot.toml" in service["command"]
    devices = {name: " ".join(services[name].get("devices", [])) for name in started}
    assert "/dev/snd" in devices["audio"] and "/dev/snd" in devices["voice"]
    assert "/dev/gpiochip0" in devices["range"] and "/dev/gpiochip0" in devices["motion"]
    assert "/dev/video0" in devices["vision"]


@pytest.mark.parametrize(
    ("file", "service", "argv"), compose_commands(), ids=lambda v: v if isinstance(v, str) else None
)
def test_every_compose_command_is_a_manami_command(file, service, argv):
    args = check_manami_command(argv, f"{file}: {service}")
    if argv[0] == "run":
        assert args.service == service  # each container runs the service it is named after


def unit_commands() -> list[tuple[str, list[str]]]:
    found = []
    wanted = " ".join(re.findall(r"^Wants=(.*)$", (SYSTEMD / "manami.target").read_text(), re.M))
    instances = re.findall(r"manami@(\w+)\.service", wanted)
    assert sorted(instances) == sorted(SERVICES)
    for unit in [*sorted(SYSTEMD.glob("*.service")), *(SYSTEMD / "tls" / name for name in TLS_DROP_INS)]:
        exec_starts = re.findall(r"^ExecStart=(.+)$", unit.read_text(), re.M)  # a drop-in: after its reset
        if not exec_starts:
            continue
        exec_start = exec_starts[-1]
        program, *argv = shlex.split(exec_start)
        assert program == "/opt/manami/.venv/bin/manami"
        for instance in instances if "%i" in exec_start else [None]:
            found.append(
                (
                    unit.name if instance is None else f"manami@{instance}.service",
                    [instance if part == "%i" else part for part in argv],
                )
            )
    return found


@pytest.mark.parametrize(("unit", "argv"), unit_commands(), ids=lambda v: v if isinstance(v, str) else None)
def test_every_systemd_command_is_a_manami_command(unit, argv):
    check_manami_command(argv, unit)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze")
@pytest.mark.parametrize("tls", [False, True], ids=["tcp", "tls"])
@pytest.mark.process
def test_systemd_units_verify(tmp_path, tls):
    """The units, and with ``tls`` the TLS drop-ins installed where docs/security.md says (systemd-analyze
    reads them from $SYSTEMD_UNIT_PATH, as it would from /etc/systemd/system)."""
    manami = Path(sys.executable).parent / "manami"
    for unit in [*SYSTEMD.glob("*.service"), *SYSTEMD.glob("*.target")]:
        name = "manami@audio.service" if unit.name == "manami@.service" else unit.name
        (tmp_path / name).write_text(unit.read_text().replace("/opt/manami/.venv/bin/manami", str(manami)))
    if tls:
        for drop_in, unit in TLS_DROP_INS.items():
            folder = tmp_path / f"{unit}.d"
            folder.mkdir()
            (folder / "tls.conf").write_text(
                (SYSTEMD / "tls" / drop_in).read_text().replace("/opt/manami/.venv/bin/manami", str(manami))
            )
    units = sorted(str(p) for p in tmp_path.iterdir() if p.is_file())
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *units],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "SYSTEMD_UNIT_PATH": f"{tmp_path}:"},
    )
    problems = [
        line for line in (result.stdout + result.stderr).splitlines() if "manami" in line and "Unit manami" not in line
    ]  # other units of this machine are not ours
    assert not problems, problems


def zenoh_file(name: str) -> zenoh.Config:
    return zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / name))


def get(config: zenoh.Config, key: str):
    return yaml.safe_load(config.get_json(key))


def toml(name: str) -> dict:
    return tomllib.loads((ROOT / "deploy" / name).read_text())


@pytest.mark.parametrize("name", ["robot-router.json5", "robot-peer.json5", "pc-client.json5"])
def test_zenoh_configs_load_with_explicit_endpoints_and_no_multicast(name):
    config = zenoh_file(name)
    assert get(config, "scouting/multicast/enabled") is False
    assert get(config, "scouting/gossip/enabled") is True
    endpoints = get(config, "listen/endpoints") if get(config, "mode") == "router" else get(config, "connect/endpoints")
    assert endpoints and all(endpoint.startswith("tcp/") for endpoint in endpoints)


@pytest.mark.parametrize(
    "name",
    [
        "robot-router.json5",
        "robot-peer.json5",
        "pc-client.json5",
        "router-tls.json5",
        "robot-tls.json5",
        "pc-tls.json5",
    ],
)
def test_zenoh_configs_reconnect_as_the_services_do(name):
    from protocol.bus import BusSettings, zenoh_config

    made = zenoh_config(BusSettings(connect=("tcp/10.0.0.1:7447",)))
    config = zenoh_file(name)
    assert get(config, "transport/link/tx/lease") == get(made, "transport/link/tx/lease")
    if get(config, "mode") != "router":
        assert get(config, "connect/retry") == get(made, "connect/retry")


def tls(endpoints: list[str]) -> list[str]:
    return [endpoint.replace("tcp/", "tls/", 1) for endpoint in endpoints]


def test_zenoh_configs_agree_with_the_robot_and_pc_configs():
    """The shipped robot and PC configs are the plain-TCP zenoh files' endpoints over mutual TLS."""
    robot, pc = toml("robot.toml"), toml("pc.toml")
    assert robot["bus"]["tls"] == pc["bus"]["tls"] == {"dir": "/etc/manami/tls"}
    assert tls(get(zenoh_file("robot-router.json5"), "listen/endpoints")) == robot["router"]["listen"]
    peer = zenoh_file("robot-peer.json5")
    robot_bus = msgspec.convert(robot["bus"], BusSettings)
    assert resolved_mode(robot_bus) == "client"  # with TLS: everything passes the router's access control
    assert tls(get(peer, "connect/endpoints")) == robot["bus"]["connect"]
    client = zenoh_file("pc-client.json5")
    assert (get(client, "mode"), tls(get(client, "connect/endpoints"))) == (pc["bus"]["mode"], pc["bus"]["connect"])
    assert robot["bus"]["multicast_scouting"] is pc["bus"]["multicast_scouting"] is False
    router_argv = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]["router"]["command"]
    assert router_argv[router_argv.index("--listen") + 1] == robot["router"]["listen"][0]


@pytest.mark.parametrize("service", sorted(HARDWARE))
def test_robot_config_builds_each_hardware_backend(service):
    section = toml("robot.toml")[service]
    assert section["backend"] == "hardware"
    registry_module = importlib.import_module(f"services.{service}.backends")
    registry = getattr(registry_module, "BACKENDS", None)
    if registry is not None:
        assert registry["hardware"] == HARDWARE[service]
    backend = load_backend(service, section["backend"], registry or {"hardware": HARDWARE[service]}, "simulated")
    # building checks every option's name and value; the hardware is touched only on enter
    backend(read_options(f"{service}.options: {backend.__name__}", backend.Options, section.get("options", {})))


def test_dockerfile_copies_what_exists_and_installs_the_robot_extra():
    dockerfile = (ROOT / "deploy" / "docker" / "Dockerfile").read_text()
    for line in re.findall(r"^COPY (.+)$", dockerfile, re.M):
        if line.startswith("--from="):
            continue  # from an earlier stage of the build, not from the repository
        *sources, _ = line.split()
        for source in sources:
            assert (ROOT / source).exists(), f"Dockerfile copies {source}, which is not in the repository"
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    # the robot extra, from the lock (tests/deploy/test_lock.py checks how); the light model's file is package data
    assert (
        "robot" in pyproject["project"]["optional-dependencies"]
        and "--extra robot --extra security --format" in dockerfile
    )
    assert re.search(r'^ENTRYPOINT \["manami"\]$', dockerfile, re.M)


def tls_containers() -> list[tuple[str, str]]:
    return [
        (override.name, name) for override in TLS_COMPOSE for name in yaml.safe_load(override.read_text())["services"]
    ]


@pytest.fixture(scope="module")
def tls_certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Certificates made here, standing in for the robot's and the PC's /etc/manami/tls."""
    out = tmp_path_factory.mktemp("tls") / "certs"
    subprocess.run(
        [sys.executable, "-m", "services.cli", "certs", "--out", str(out)], check=True, capture_output=True, timeout=60
    )
    return out


@functools.cache
def merged_compose(override: str) -> dict:
    """The override on top of its compose file, validated, then merged as docker-compose does."""
    path = ROOT / "deploy" / "docker" / override
    files = [part for file in (TLS_COMPOSE[path], path) for part in ("-f", str(file))]
    validated = subprocess.run(
        ["docker-compose", *files, "config", "-q"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert validated.returncode == 0, validated.stderr
    return compose_config(TLS_COMPOSE[path], path)


@needs_compose
@pytest.mark.parametrize(("override", "service"), tls_containers())
@pytest.mark.process
def test_the_tls_compose_overrides_give_each_container_its_identity_and_tls_endpoints(
    override, service, tls_certs, monkeypatch
):
    """The override validates on top of its compose file; the merged container mounts the identity, and
    its command with its environment makes a config whose zenoh session is mutual TLS only (every
    endpoint tls/, the router's ACL found)."""
    from protocol.bus import zenoh_config
    from services.config import config_from_args
    from services.common.service import service_overrides
    from services.router.__main__ import router_settings

    container = merged_compose(override)["services"][service]
    assert "/etc/manami/tls:/etc/manami/tls:ro" in container["volumes"]
    # the PC's one identity; on the robot each service's own (robot/<service>/ of manami certs)
    mounted = "/etc/manami/tls" if service == "learner" else f"/etc/manami/tls/{service}"
    assert container["environment"]["MANAMI__BUS__TLS__DIR"] == mounted

    identity = tls_certs / ("pc" if service == "learner" else "robot")
    for name in [n for n in os.environ if n.startswith("MANAMI")]:
        monkeypatch.delenv(name)
    for name, value in container["environment"].items():
        monkeypatch.setenv(name, value.replace("/etc/manami/tls", str(identity)).replace("/opt/manami", str(ROOT)))
    argv = [part.replace("/etc/manami/", f"{ROOT / 'deploy'}/") for part in container["command"]]
    args = check_manami_command(argv, f"{override}: {service}")
    config = config_from_args(args, service_overrides(args))
    if service == "router":
        settings, extra = router_settings(config)
        assert extra["access_control"]["enabled"] is True
    else:
        settings = config.bus
    field = "listen/endpoints" if service == "router" else "connect/endpoints"
    endpoints = json.loads(zenoh_config(settings).get_json(field))
    assert endpoints and all(e.startswith("tls/") for e in endpoints)
