"""Run every benchmark module of this folder (each has a ``main() -> int``), one after another."""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path


def main() -> int:
    failed = 0
    for module in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda m: m.name):
        if module.name.startswith("_"):
            continue
        print(f"\n=== bench.{module.name} ===", flush=True)
        failed += int(importlib.import_module(f"bench.{module.name}").main() or 0) != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
