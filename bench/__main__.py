"""``python -m bench``: run every benchmark in turn."""

import sys

from bench import bus_step

BENCHMARKS = [bus_step.main]

if __name__ == "__main__":
    sys.exit(max(benchmark([]) for benchmark in BENCHMARKS))
