"""The ``manami`` command loads only the module of the command it runs."""

import subprocess
import sys

import pytest

from services.cli import COMMANDS

HEAVY = ("scipy", "matplotlib", "cv2", "onnxruntime", "cryptography", "services.experiments")


@pytest.mark.parametrize("command", ["run", "up", "sim", "echo"])
def test_a_command_imports_only_its_own_module(command):
    probe = (
        "import sys, services.cli as cli\n"
        f"try:\n    cli.main([{command!r}, '--help'])\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
        f"print(sorted(n for n, (m, _) in cli.COMMANDS.items() if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    heavy, loaded = out.stdout.strip().splitlines()[-2:]
    assert heavy == "[]"
    assert loaded == repr([command])


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "services.cli", "--help"], capture_output=True, text=True,
                         timeout=60, check=True)
    for name in COMMANDS:
        assert name in out.stdout


@pytest.mark.parametrize(("command", "flag"), [("up", "--algorithm"), ("sim", "--algorithm"),
                                                ("experiment", "run")])
def test_every_help_lists_the_registered_algorithms(command, flag):
    from services.learner import ALGORITHMS

    argv = [command, "run", "--help"] if flag == "run" else [command, "--help"]
    out = subprocess.run([sys.executable, "-m", "services.cli", *argv], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    text = "".join(out.split())  # argparse wraps lines, also at hyphens
    for name, kind in ALGORITHMS.items():
        assert "".join(f"{name}: {kind.description}".split()) in text, name
