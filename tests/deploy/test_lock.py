"""The lock: uv.lock pins every dependency of every extra, with hashes, for every platform that ships, and
every set-up installs from it (the set-up script, the image, the wheel test)."""

from __future__ import annotations

import functools
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name, parse_wheel_filename

ROOT = Path(__file__).resolve().parents[2]
LOCK = tomllib.loads((ROOT / "uv.lock").read_text())
UV = str(Path(sys.executable).with_name("uv"))
#: the platforms that ship: a Raspberry Pi's and a PC's Linux, Python 3.11 to 3.13
TARGETS = [(python, machine) for python in ("3.11", "3.12", "3.13") for machine in ("x86_64", "aarch64")]
#: the packages that PyPI has no Linux wheel of: built on the machine (gcc and python3-dev in
#: deploy/apt-packages.txt, the image's apt line)
BUILT_FROM_SOURCE = {"pyaudio", "rpi-gpio"}


def packages() -> dict[tuple[str, str], dict[str, object]]:
    return {(p["name"], p["version"]): p for p in LOCK["package"] if "registry" in p["source"]}


@pytest.mark.process
def test_the_lock_matches_pyproject() -> None:
    checked = subprocess.run([UV, "lock", "--check", "--offline"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert checked.returncode == 0, f"uv.lock is not pyproject.toml's lock; run make lock:\n{checked.stderr}"


def test_every_locked_file_has_its_hash() -> None:
    for package in packages().values():
        files = list(package.get("wheels", [])) + ([package["sdist"]] if "sdist" in package else [])  # type: ignore[call-overload]
        assert files, package["name"]
        for file in files:
            assert re.fullmatch(r"sha256:[0-9a-f]{64}", file["hash"]), (package["name"], file["url"])


def test_the_lock_is_for_the_platforms_that_ship() -> None:
    assert LOCK["supported-markers"] == [
        f"python_full_version < '3.14' and platform_machine == '{m}' and sys_platform == 'linux'"
        for m in ("x86_64", "aarch64")
    ]


def _wheel_fits(filename: str, python: str, machine: str) -> bool:
    _, _, _, tags = parse_wheel_filename(filename)
    minor = int(python.split(".")[1])
    for tag in tags:
        platform_fits = tag.platform == "any" or (
            tag.platform.startswith("manylinux") and tag.platform.endswith(machine)
        )
        if tag.interpreter.startswith("py3"):
            python_fits = True
        elif tag.abi == "abi3":
            python_fits = int(tag.interpreter.removeprefix("cp3")) <= minor
        else:
            python_fits = tag.interpreter == f"cp3{minor}"
        if platform_fits and python_fits:
            return True
    return False


@functools.cache
def everything_exported() -> str:
    """Every requirement of every extra and group, with its environment markers (one export for all targets)."""
    return subprocess.run(
        [UV, "export", "--frozen", "--all-extras", "--all-groups", "--no-emit-project", "--no-header", "--no-hashes"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout


@pytest.mark.parametrize(("python", "machine"), TARGETS, ids=[f"py{p}-{m}" for p, m in TARGETS])
@pytest.mark.process
def test_every_dependency_of_every_extra_installs_on_each_platform(python: str, machine: str) -> None:
    """What `uv sync --locked --all-extras --all-groups` would install there has a wheel for it in the lock
    (or is one of the few built from source), so no robot or PC ends up with a resolver's surprise."""
    exported = everything_exported()
    environment = {
        "python_full_version": f"{python}.0",
        "python_version": python,
        "platform_machine": machine,
        "sys_platform": "linux",
        "platform_system": "Linux",
        "implementation_name": "cpython",
        "platform_python_implementation": "CPython",
        "os_name": "posix",
    }
    locked = packages()
    chosen = []
    for line in exported.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        requirement = Requirement(line)
        if requirement.marker is None or Marker(str(requirement.marker)).evaluate(environment):
            chosen.append(requirement)
    assert len(chosen) > 80
    for requirement in chosen:
        (version,) = (str(s.version) for s in requirement.specifier)
        package = locked[(canonicalize_name(requirement.name), version)]
        if requirement.name in BUILT_FROM_SOURCE:
            assert "sdist" in package
            continue
        wheels = [w["url"].rsplit("/", 1)[1] for w in package.get("wheels", [])]  # type: ignore[attr-defined]
        assert any(_wheel_fits(w, python, machine) for w in wheels), f"no wheel of {requirement} for {python} {machine}"


def test_uv_itself_is_the_locked_uv_pinned_by_hash() -> None:
    bootstrap = (ROOT / "deploy" / "uv-requirements.txt").read_text()
    (locked,) = (p["version"] for p in LOCK["package"] if p["name"] == "uv")
    assert re.search(rf"^uv=={re.escape(locked)} ", bootstrap, re.M), "deploy/uv-requirements.txt: run make lock"
    hashes = set(re.findall(r"--hash=sha256:([0-9a-f]{64})", bootstrap))
    (uv_package,) = (p for p in LOCK["package"] if p["name"] == "uv")
    for machine in ("x86_64", "aarch64"):
        fitting = {
            w["hash"].removeprefix("sha256:")
            for w in uv_package["wheels"]
            if _wheel_fits(w["url"].rsplit("/", 1)[1], "3.11", machine)
        }
        assert fitting and fitting <= hashes, machine


def test_every_set_up_installs_from_the_lock() -> None:
    setup = (ROOT / "deploy" / "setup-dev.sh").read_text()
    assert re.search(r'"\$venv/bin/uv" sync "\$\{sync\[@\]\}"', setup) and "sync=(--locked" in setup
    assert "--require-hashes" in setup and "deploy/uv-requirements.txt" in setup
    assert "pip install -e" not in setup and "install -e" not in setup
    dockerfile = (ROOT / "deploy" / "docker" / "Dockerfile").read_text()
    assert "uv export --frozen" in dockerfile and "--extra robot --extra security --format" in dockerfile
    installs = re.findall(r"pip install [^\n]*", dockerfile)
    assert installs and all("--no-deps" in line for line in installs)
    assert sum("--require-hashes" in line for line in installs) == 3  # uv, setuptools, the robot's requirements
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r'^lock:\n\tPYTHON="\$\(PYTHON\)" bash deploy/lock\.sh \$\(PACKAGE\)$', makefile, re.M)


def test_every_installed_package_accepts_this_python_as_pip_would() -> None:
    """uv installs a locked package whose Requires-Python refuses the interpreter; pip, which the image
    installs with, stops there (backports-strenum 1.3.1, <3.11, under ai-edge-litert 2.4.1 did)."""
    import importlib.metadata
    import platform

    from packaging.specifiers import SpecifierSet

    running = platform.python_version()
    refused = sorted(
        f"{d.metadata['Name']} {d.version} (Requires-Python {d.metadata['Requires-Python']})"
        for d in importlib.metadata.distributions()
        if d.metadata["Requires-Python"] and running not in SpecifierSet(d.metadata["Requires-Python"])
    )
    assert refused == [], f"pip would refuse these on Python {running}; fix their metadata in pyproject.toml"
