"""An environment in which every Python process finds some modules missing, as if they were not installed
(a ``sitecustomize`` on ``PYTHONPATH`` that refuses them): what `make demo` or a plain `pip install manami`
leaves out."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def without_modules(modules: Iterable[str], folder: Path) -> dict[str, str]:
    """This process's environment (no ``MANAMI*``) with the checkout on the path and ``modules`` unimportable."""
    blocked = tuple(modules)
    blocker = folder / "block"
    blocker.mkdir()
    (blocker / "sitecustomize.py").write_text(
        "import sys\n"
        f"BLOCKED = {blocked!r}\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in BLOCKED:\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Block())\n"
    )
    environment = {k: v for k, v in os.environ.items() if not k.startswith("MANAMI")}
    environment["PYTHONPATH"] = os.pathsep.join([str(blocker), str(ROOT)])
    return environment
