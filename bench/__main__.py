"""``python -m bench [NAME ...]``: run the benchmark modules in bench/ (all by default) in turn;
exit with the worst status. ``--help`` lists them."""

import argparse
import ast
import importlib
import pkgutil
import sys
from pathlib import Path

import bench

HELPERS = {"common"}  # and every module whose name starts with "_"


def benchmarks() -> dict[str, str]:
    """Each benchmark's name and the first line of its docstring (read, not imported: some load models)."""
    found = {}
    for module in sorted(m.name for m in pkgutil.iter_modules(bench.__path__)):
        if module in HELPERS or module.startswith("_"):
            continue
        source = Path(bench.__path__[0], f"{module}.py")
        doc = ast.get_docstring(ast.parse(source.read_text())) if source.exists() else None
        found[module] = (doc or "").strip().splitlines()[0] if doc else ""
    return found


def main(argv: list[str] | None = None) -> int:
    available = benchmarks()
    parser = argparse.ArgumentParser(
        prog="python -m bench",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run manami's benchmarks, each printing its figures; with no NAME, all of them.",
        epilog="benchmarks:\n"
        + "\n".join(f"  {name:<16} {line}" for name, line in available.items())
        + "\n\neach takes its own options: python -m bench.NAME --help",
    )
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all)")
    args = parser.parse_args(argv)
    unknown = [name for name in args.names if name not in available]
    if unknown:
        parser.error(f"no benchmark {', '.join(unknown)}; expected some of {', '.join(available)}")
    status = 0
    for module in args.names or list(available):
        print(f"\n=== bench.{module} ===", flush=True)
        status = max(status, importlib.import_module(f"bench.{module}").main([]) or 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
