"""What every benchmark prints beside its figures: the machine, the versions, the method."""

from __future__ import annotations

import os
import platform
import statistics
import sys
from importlib import metadata


def machine_line(packages: tuple[str, ...] = ("numpy", "msgspec", "eclipse-zenoh")) -> str:
    versions = []
    for name in packages:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    cpu = platform.processor() or platform.machine()
    return (
        f"machine: {platform.node()} {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; "
        f"Python {sys.version.split()[0]}; " + ", ".join(versions)
    )


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q / 100 * len(ordered)))]


def summary_us(samples: list[float]) -> str:
    """Median, p99 and mean of samples given in seconds, in microseconds."""
    us = [s * 1e6 for s in samples]
    return f"median {statistics.median(us):.2f} us, p99 {percentile(us, 99):.2f} us, mean {statistics.fmean(us):.2f} us"
