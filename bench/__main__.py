"""``python -m bench``: run every benchmark module in bench/ in turn; exit with the worst status."""

import importlib
import pkgutil
import sys

import bench

HELPERS = {"common"}  # and every module whose name starts with "_"


def main() -> int:
    status = 0
    names = (m.name for m in pkgutil.iter_modules(bench.__path__))
    for module in sorted(n for n in names if n not in HELPERS and not n.startswith("_")):
        print(f"\n=== bench.{module} ===", flush=True)
        status = max(status, importlib.import_module(f"bench.{module}").main([]) or 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
