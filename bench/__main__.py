"""Run every benchmark in bench/ in turn."""

import importlib
import pkgutil

import bench

for module in sorted(m.name for m in pkgutil.iter_modules(bench.__path__)):
    if module in {"common", "__main__"}:
        continue
    print(f"\n=== bench.{module} ===")
    importlib.import_module(f"bench.{module}").main()
