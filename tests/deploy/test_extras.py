"""Help works in every install: with the extras' modules made unimportable (SciPy, Matplotlib,
cryptography, ...: what `make demo` and a plain `pip install manami` leave out), `manami --help` and
each command's `--help` still work, and running a command that needs an extra says which, in one
line, instead of a traceback."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from services.cli import COMMANDS
from services.common.extras import EXTRA_OF_MODULE
from tests.blocked_imports import without_modules

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
#: the study tools' and the certificates' modules: not in the demo's install
BLOCKED = ("scipy", "matplotlib", "statsmodels", "jinja2", "threadpoolctl", "cryptography")


def without_extras(tmp_path: Path) -> dict[str, str]:
    """An environment whose every Python process finds none of ``BLOCKED`` (as if not installed)."""
    return without_modules(BLOCKED, tmp_path)


def manami(environment: dict[str, str], cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=environment,
        cwd=cwd,
    )


def test_every_help_works_without_the_extras(tmp_path: Path) -> None:
    environment = without_extras(tmp_path)
    top = manami(environment, tmp_path, "--help")
    assert top.returncode == 0, top.stderr
    assert all(name in top.stdout for name in COMMANDS)
    # every command's --help in one interpreter (each a fresh parse, its module imported as it runs)
    script = (
        "import contextlib, io, json, sys\n"
        "from services.cli import COMMANDS, main\n"
        "found = {}\n"
        "for name in COMMANDS:\n"
        "    out = io.StringIO()\n"
        "    with contextlib.redirect_stdout(out):\n"
        "        try:\n"
        "            main([name, '--help'])\n"
        "        except SystemExit as exit:\n"
        "            found[name] = (exit.code, out.getvalue())\n"
        "print(json.dumps(found))\n"
    )
    helps = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=environment, cwd=tmp_path
    )
    assert helps.returncode == 0, helps.stderr
    found = json.loads(helps.stdout)
    assert sorted(found) == sorted(COMMANDS)
    for name, (code, text) in found.items():
        assert code == 0 and text.startswith(f"usage: manami {name} "), (name, text)
    assert "--paper" in found["analyze"][1] and "--out OUT" in found["certs"][1]  # their own arguments
    probe = subprocess.run([sys.executable, "-c", "import scipy"], capture_output=True, text=True, env=environment)
    assert "No module named 'scipy'" in probe.stderr  # the blocker works


@pytest.mark.parametrize(
    ("args", "extra", "module"),
    [
        (("analyze", "--paper", "--out", "out"), "experiments", "scipy"),
        (("plan", "--paper", "--out", "out"), "experiments", "scipy"),
        (("virtual", "--participants", "2", "--steps", "2", "--out", "out"), "experiments", "scipy"),
        (("figures", "--study", "study"), "experiments", "matplotlib"),
        (("certs", "--out", "certs"), "security", "cryptography"),
    ],
)
def test_a_command_whose_extra_is_missing_says_which_to_install(
    tmp_path: Path, args: tuple[str, ...], extra: str, module: str
) -> None:
    result = manami(without_extras(tmp_path), tmp_path, *args)
    assert result.returncode == 2
    assert result.stderr == (
        f"manami {args[0]} needs the {extra} extra ({module} is not installed): pip install 'manami[{extra}]'\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["block"]  # nothing made before it said so


def test_each_module_is_named_with_the_extra_that_installs_it() -> None:
    """The table against pyproject.toml: the distribution each module comes from (this install has every
    extra) is a requirement of the extra the table names."""
    distributions = importlib.metadata.packages_distributions()
    extras = PYPROJECT["project"]["optional-dependencies"]
    for module, named in EXTRA_OF_MODULE.items():
        (distribution, *_) = distributions[module]
        for extra in named:
            wanted = {Requirement(r).name.lower() for r in extras[extra]}
            assert distribution.lower().replace("_", "-") in wanted, (module, extra, distribution)
    # and every extra that installs one of the table's distributions is named with it
    for module, named in EXTRA_OF_MODULE.items():
        (distribution, *_) = distributions[module]
        installing = {
            extra
            for extra, requirements in extras.items()
            if distribution.lower().replace("_", "-") in {Requirement(r).name.lower() for r in requirements}
            and extra != "dev"
        }
        assert installing == set(named), (module, installing, named)
