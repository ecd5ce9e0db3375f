"""``python -m bench``: run every benchmark in turn."""

import sys

from bench import audio_cpu, vision_deepface, vision_light

BENCHMARKS = [audio_cpu.main, vision_light.main, vision_deepface.main]

if __name__ == "__main__":
    sys.exit(max(benchmark([]) for benchmark in BENCHMARKS))
