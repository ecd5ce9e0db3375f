"""What every benchmark shares: the machine line it prints first, and percentiles."""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.startswith(("model name", "Model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_line(*packages: str) -> str:
    """The machine, its load when the benchmark starts, and the versions of ``packages``."""
    versions = []
    for name in packages:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} (not installed)")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"machine: {platform.node()}, {_cpu_model()}, {os.cpu_count()} cores, {platform.system()} "
        f"{platform.release()} {platform.machine()}, load average {load} at the start\n"
        f"versions: Python {platform.python_version()}" + "".join(f", {v}" for v in versions)
    )


def cpu_seconds(pid: int) -> float:
    """The CPU seconds (user + system) process ``pid`` has used so far; ``OSError`` once it is gone."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_seconds_of(pids: Mapping[str, int]) -> dict[str, float]:
    """``cpu_seconds`` of each named process, the ones gone left out."""
    used = {}
    for name, pid in pids.items():
        try:
            used[name] = cpu_seconds(pid)
        except OSError:
            pass
    return used


def percentile(values: list[float], q: float) -> float:
    """The nearest-rank ``q``-th percentile (``q`` in 0..100)."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * len(ordered) + 0.5) - 1))]


def summary_us(samples: list[float]) -> str:
    """Median, p99 and mean of samples given in seconds, in microseconds."""
    us = [s * 1e6 for s in samples]
    return f"median {statistics.median(us):.2f} us, p99 {percentile(us, 99):.2f} us, mean {statistics.fmean(us):.2f} us"


def run_child(module: str, *args: str, timeout: float = 300) -> dict:
    """``python -m module args`` in a fresh process (its own memory, its own first run), from the
    checkout; its figures are the JSON object on its last line of output."""
    result = subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    figures: dict = json.loads(result.stdout.strip().splitlines()[-1])
    return figures
