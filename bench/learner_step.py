"""Learner speed: ``choose`` + ``learn`` per step, and a whole offline session of 10,000 steps.

Targets (issue 2): choose + learn at most 20 us per step (median) for both algorithms; an offline
session of 10,000 steps under 1 s. Method: a step is timed with perf_counter_ns around choose and
learn on states and rewards drawn beforehand; the session is timed end to end (person model,
scoring, step log written and flushed every step) with the state saved at the end, and once more
with the state also saved atomically every step, to show what a per-step save costs on this disk.
"""

from __future__ import annotations

import random
import statistics
import sys
import tempfile
import time

from bench.common import machine_line, summary_us
from services.learner.algorithms import ALGORITHMS
from services.learner.scoring import reward_for
from services.sim import run_offline_session


def step_times(algorithm: str, steps: int = 50_000) -> list[float]:
    learner = ALGORITHMS[algorithm](seed=1)
    draw = random.Random(2)
    next_states = [draw.randrange(4) for _ in range(steps)]
    clock = time.perf_counter_ns
    samples = []
    for next_state in next_states:
        start = clock()
        choice = learner.choose(learner.state)
        learner.learn(learner.state, choice, reward_for(next_state), next_state)
        samples.append((clock() - start) / 1e9)
    return samples


def main(argv: list[str] | None = None) -> int:
    print(__doc__.strip().splitlines()[0])
    print(machine_line("numpy", "msgspec"))
    for algorithm in ALGORITHMS:
        samples = step_times(algorithm)
        verdict = "ok" if statistics.median(samples) <= 20e-6 else "MISSED (target 20 us)"
        print(f"  {algorithm:>4} choose+learn over {len(samples)} steps: {summary_us(samples)}  [{verdict}]")
    for algorithm in ALGORITHMS:
        for every, label in ((0, "state saved at the end"), (1, "state saved every step")):
            with tempfile.TemporaryDirectory() as folder:
                summary = run_offline_session(algorithm, steps=10_000, seed=0, data_dir=folder, checkpoint_every=every)
            verdict = "ok" if summary.seconds < 1.0 else "over 1 s"
            print(f"  {algorithm:>4} offline session, 10,000 steps, {label}: {summary.seconds:.3f} s  [{verdict}]")

    return 0


if __name__ == "__main__":
    sys.exit(main())
