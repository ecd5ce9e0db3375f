"""``python -m bench``: run every benchmark module in bench/ in turn; exit with the worst status."""

import importlib
import pkgutil
import sys

import bench

HELPERS = {"common", "__main__"}


def main() -> int:
    status = 0
    for module in sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name not in HELPERS):
        print(f"\n=== bench.{module} ===", flush=True)
        status = max(status, importlib.import_module(f"bench.{module}").main([]) or 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
