"""Virtual experiments: the vectorized engine against looping the per-step learner, on one core.

Targets (issue 5): 10,000 participants x 300 steps x 2 algorithms (FRAC-Q, Q) in at most 10 s on one
core, and at least 20 times the throughput (participant-steps per second) of looping the per-step
learner over the same participants. Method: the process is pinned to one CPU (sched_setaffinity)
and every thread pool is limited to 1 thread (threadpoolctl; the engine makes no BLAS calls, so
OPENBLAS_CORETYPE, if set here, does not matter to it). The engine run is ``run_virtual`` end to
end: population, person model, scoring, learning, per-step statistics and the questionnaire. The
loop runs the same first participants (same preferences and boredom, same parameters) through
``SimulatedPerson.respond`` and ``settle_step`` (the offline session's path without the log file),
one participant after another, for the same 300 steps and both algorithms. Both are timed with
perf_counter in this one run; the ratio is of throughputs.
"""

from __future__ import annotations

import os
import sys
import time

from bench.common import machine_line
from protocol.catalogue import load_catalogue
from services.experiments.virtual import VirtualConfig, draw_population, run_virtual
from services.learner.algorithms import make_learner
from services.learner.step import settle_step
from services.participant.person import PersonParams, SimulatedPerson

PARTICIPANTS, STEPS, ALGORITHMS = 10_000, 300, ("frac", "q")
LOOPED = 200  # participants looped per algorithm: enough for a stable rate, a few seconds


def loop_per_step(config: VirtualConfig, count: int) -> float:
    """Seconds to run ``count`` participants x steps x algorithms through the per-step learner."""
    catalogue = load_catalogue()
    preferences, rates = draw_population(config, catalogue)
    started = time.perf_counter()
    for algorithm in config.algorithms:
        for i in range(count):
            person = SimulatedPerson(
                catalogue,
                seed=i,
                params=PersonParams(preferences=tuple(preferences[i]), **{k: float(v[i]) for k, v in rates.items()}),
            )
            learner = make_learner(algorithm, catalogue=catalogue, seed=i)
            for _ in range(config.steps):
                choice = learner.choose(learner.state)
                response = person.respond(choice.action)
                settle_step(learner, choice, response.talk_seconds, response.distance_cm, response.emotion)
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    from threadpoolctl import threadpool_info, threadpool_limits

    print(__doc__.strip().splitlines()[0])
    print(machine_line("numpy", "scipy", "threadpoolctl"))
    pinned = "not pinned (no sched_setaffinity)"
    previous = None
    if hasattr(os, "sched_setaffinity"):
        previous = os.sched_getaffinity(0)
        cpu = min(previous)
        os.sched_setaffinity(0, {cpu})
        pinned = f"pinned to CPU {cpu}"
    try:
        with threadpool_limits(limits=1):
            pools = (
                ", ".join(
                    f"{p['internal_api']} {p.get('version')} threads={p['num_threads']}" for p in threadpool_info()
                )
                or "none loaded"
            )
            print(
                f"  one core: {pinned}; thread pools: {pools}; "
                f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}"
            )
            config = VirtualConfig(participants=PARTICIPANTS, steps=STEPS, algorithms=ALGORITHMS)
            run_virtual(VirtualConfig(participants=100, steps=5, algorithms=ALGORITHMS))  # warm-up
            started = time.perf_counter()
            result = run_virtual(config)
            engine_seconds = time.perf_counter() - started
            loop_seconds = loop_per_step(config, LOOPED)
    finally:
        if previous is not None:
            os.sched_setaffinity(0, previous)
    engine_rate = PARTICIPANTS * STEPS * len(ALGORITHMS) / engine_seconds
    loop_rate = LOOPED * STEPS * len(ALGORITHMS) / loop_seconds
    ratio = engine_rate / loop_rate
    split = ", ".join(f"{name} {run.seconds:.2f} s" for name, run in result.runs.items())
    verdict = "ok" if engine_seconds <= 10 else "MISSED (target 10 s)"
    print(
        f"  engine: {PARTICIPANTS:,} participants x {STEPS} steps x {len(ALGORITHMS)} algorithms in "
        f"{engine_seconds:.2f} s ({split}); {engine_rate / 1e6:.2f} M participant-steps/s  [{verdict}]"
    )
    print(
        f"  per-step learner loop: {LOOPED} participants x {STEPS} steps x {len(ALGORITHMS)} algorithms in "
        f"{loop_seconds:.2f} s; {loop_rate / 1e3:.1f} k participant-steps/s "
        f"(10,000 participants would take about {PARTICIPANTS / LOOPED * loop_seconds:.0f} s)"
    )
    verdict = "ok" if ratio >= 20 else "MISSED (target 20x)"
    print(f"  throughput ratio engine / loop: {ratio:.1f}x  [{verdict}]")
    sys.stdout.flush()

    return 0


if __name__ == "__main__":
    sys.exit(main())
