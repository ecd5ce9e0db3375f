"""``python -m bench --help`` prints help and runs nothing; a name it does not know is an error."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import bench

ROOT = Path(__file__).resolve().parents[1]


def test_bench_help_lists_every_benchmark_and_runs_none():
    out = subprocess.run(
        [sys.executable, "-m", "bench", "--help"], capture_output=True, text=True, timeout=60, check=True, cwd=ROOT
    )
    names = [m.name for m in pkgutil.iter_modules(bench.__path__) if m.name != "common" and not m.name.startswith("_")]
    assert names and all(f"  {name} " in out.stdout for name in names), out.stdout
    assert "===" not in out.stdout  # no benchmark ran


def test_bench_names_an_unknown_benchmark():
    out = subprocess.run(
        [sys.executable, "-m", "bench", "no_such_bench"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert out.returncode == 2 and "no benchmark no_such_bench" in out.stderr
