"""Golden step logs: the same seeds and the same events give the same steps as before the refactor.

The files next to this one were written by the code of before issue 12's refactor (run this file as
a script to write them again: ``.venv/bin/python tests/golden/test_golden.py``; only do that for a
change of behaviour that is meant). Each record is compared field by field on the fields the golden
file has; wall-clock ``time`` is not compared. Records may gain fields (appended with defaults).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest

from protocol.messages import (
    Actuator,
    ActuatorDone,
    DistanceReading,
    Emotion,
    EmotionReading,
    TalkReading,
)
from services.learner import cycle as cycle_module
from services.learner.algorithms import make_learner
from services.learner.cycle import InteractionCycle, Liveliness
from services.sim import run_offline_session

HERE = Path(__file__).parent
#: wall-clock fields, the only ones not compared
CLOCK_FIELDS = frozenset({"time"})
SESSIONS = [("frac", 300, 7), ("q", 300, 11)]
ALGORITHMS = ["frac", "q"]


def offline_log(algorithm: str, steps: int, seed: int, folder: Path) -> list[dict[str, Any]]:
    run_offline_session(algorithm, steps=steps, seed=seed, data_dir=folder)
    lines = (folder / f"steps-{algorithm}.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines]


# --- the scripted cycle: every path of a step, in one deterministic run ---------------------------
R = "r1"


def talk(step: int, seconds: float | None) -> TalkReading:
    return TalkReading(robot=R, step=step, seconds=seconds)


def dist(step: int, cm: float | None) -> DistanceReading:
    return DistanceReading(robot=R, step=step, cm=cm)


def face(step: int, emotion: Emotion | None) -> EmotionReading:
    return EmotionReading(robot=R, step=step, emotion=emotion)


def done(step: int, service: Actuator, ok: bool = True) -> ActuatorDone:
    return ActuatorDone(robot=R, step=step, service=service, ok=ok)


def _happy(step: int, t: float) -> list[tuple[str, Any, float]]:
    return [
        ("handle", done(step, "motion"), t),
        ("handle", done(step, "voice"), t + 0.1),
        ("handle", talk(step, 9.5), t + 1),
        ("handle", dist(step, 18.0), t + 1.1),
        ("handle", face(step, Emotion.HAPPY), t + 1.2),
    ]


def script() -> list[tuple[str, Any, float]]:
    """(call, event, now): ``begin`` starts a step, ``handle`` feeds an event, ``expire`` a deadline."""
    s: list[tuple[str, Any, float]] = []
    s += [("begin", None, 0.0), *_happy(1, 0.1)]
    # step 2: voice fails, talk answers "no reading", distance misses its deadline, emotion sad
    s += [
        ("begin", None, 10.0),
        ("handle", done(2, "voice", ok=False), 10.1),
        ("handle", done(2, "motion"), 10.2),
        ("handle", talk(2, None), 11.0),
        ("expire", None, 13.0),
        ("expire", None, 13.6),
        ("handle", face(2, Emotion.SAD), 14.0),
    ]
    # step 3: voice goes away before it; motion never reports (the actuators' deadline passes)
    s += [
        ("handle", Liveliness("voice", False), 19.0),
        ("begin", None, 20.0),
        ("expire", None, 25.0),
        ("handle", talk(3, 4.0), 26.0),
        ("handle", dist(3, 150.0), 26.1),
        ("handle", face(3, Emotion.ANGRY), 26.2),
    ]
    # step 4: readings arrive early (inject), a stale one for step 2, vision dies while asked
    s += [
        ("handle", talk(4, 12.0), 29.0),
        ("handle", dist(2, 30.0), 29.1),
        ("begin", None, 30.0),
        ("handle", done(4, "motion"), 30.1),
        ("handle", dist(4, 60.0), 30.2),
        ("handle", Liveliness("vision", False), 30.3),
    ]
    # step 5: the sensors all gone mid-step: the step is abandoned and taken again
    s += [
        ("handle", Liveliness("voice", True), 39.0),
        ("handle", Liveliness("vision", True), 39.1),
        ("begin", None, 40.0),
        ("handle", done(5, "motion"), 40.1),
        ("handle", done(5, "voice"), 40.2),
        ("handle", Liveliness("audio", False), 40.3),
        ("handle", Liveliness("range", False), 40.4),
        ("handle", Liveliness("vision", False), 40.5),
    ]
    s += [
        ("handle", Liveliness("audio", True), 49.0),
        ("handle", Liveliness("range", True), 49.1),
        ("handle", Liveliness("vision", True), 49.2),
        ("begin", None, 50.0),
        *_happy(5, 50.1),
    ]
    # steps 6..25: plain steps, so the learner's choices over its updates are pinned too
    for step in range(6, 26):
        t = step * 10.0
        s += [
            ("begin", None, t),
            ("handle", done(step, "motion"), t + 0.1),
            ("handle", done(step, "voice"), t + 0.2),
            ("handle", talk(step, float(step % 12)), t + 1),
            ("handle", dist(step, 10.0 * (step % 13)), t + 1.1),
            ("handle", face(step, tuple(Emotion)[step % len(Emotion)]), t + 1.2),
        ]
    return s


def apply(
    script_: list[tuple[str, Any, float]], alive: set[str], cycle: InteractionCycle
) -> Iterator[tuple[str, float, list[Any]]]:
    """Liveliness events change ``alive`` before the cycle hears of them, as AliveServices does."""
    for call, event, now in script_:
        if isinstance(event, Liveliness):
            (alive.add if event.up else alive.discard)(event.service)
        method = getattr(cycle, call)
        out = method(now) if event is None else method(event, now)
        yield call, now, out


def cycle_log(algorithm: str) -> list[dict[str, Any]]:
    """Every call of the script and what it returned, with the cycle's phase and counters after it."""
    alive = {"audio", "range", "vision", "motion", "voice"}
    deadlines = cycle_module.Deadlines(actuators=5.0, talk=2.0, distance=0.5, emotion=1.0, grace=0.1)
    learner = make_learner(algorithm, seed=5)
    cycle = InteractionCycle(learner, R, deadlines, alive, clock=lambda: 0.0)
    entries: list[dict[str, Any]] = []
    for call, now, out in apply(script(), alive, cycle):
        entries.append(
            {
                "call": call,
                "now": now,
                "phase": cycle.phase.value,
                "step": cycle.step,
                "stale": cycle.stale,
                "abandoned": cycle.abandoned,
                "deadline": cycle.deadline,
                "out": json.loads(msgspec.json.encode(out)),
            }
        )
    entries.append({"q": learner.q.tolist()})
    return entries


# --- comparison -------------------------------------------------------------------------------------
def assert_same(golden: Any, now: Any, where: str) -> None:
    """Field by field: every field the golden value has, equal (clock fields skipped)."""
    if isinstance(golden, dict):
        assert isinstance(now, dict), f"{where}: expected a mapping, got {now!r}"
        for name, value in golden.items():
            if name in CLOCK_FIELDS:
                continue
            assert name in now, f"{where}: field {name!r} is gone"
            assert_same(value, now[name], f"{where}.{name}")
    elif isinstance(golden, list):
        assert isinstance(now, list) and len(now) == len(golden), f"{where}: {len(golden)} items, got {now!r}"
        for i, (g, n) in enumerate(zip(golden, now)):
            assert_same(g, n, f"{where}[{i}]")
    else:
        assert now == golden, f"{where}: {now!r}, golden {golden!r}"


def read_golden(name: str) -> list[Any]:
    return [json.loads(line) for line in (HERE / name).read_text(encoding="utf-8").splitlines()]


@pytest.mark.parametrize(("algorithm", "steps", "seed"), SESSIONS)
def test_offline_session_matches_its_golden_log(tmp_path: Path, algorithm: str, steps: int, seed: int) -> None:
    golden = read_golden(f"offline-{algorithm}.jsonl")
    assert len(golden) == steps
    assert_same(golden, offline_log(algorithm, steps, seed, tmp_path), f"offline-{algorithm}")


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_scripted_cycle_matches_its_golden_log(algorithm: str) -> None:
    golden = read_golden(f"cycle-{algorithm}.jsonl")
    records = [o for e in golden for o in e.get("out", []) if o.get("type") == "step"]
    assert {r["step"] for r in records} == set(range(1, 26))  # every step settled, step 5 once
    assert any(r["degraded"] for r in records) and any(r["missing_actuators"] for r in records)
    assert_same(golden, cycle_log(algorithm), f"cycle-{algorithm}")


def write_golden(entries: list[Any], name: str) -> None:
    text = "".join(json.dumps(entry, sort_keys=True) + "\n" for entry in entries)
    (HERE / name).write_text(text, encoding="utf-8")


if __name__ == "__main__":
    import tempfile

    for algorithm_, steps_, seed_ in SESSIONS:
        with tempfile.TemporaryDirectory() as tmp:
            write_golden(offline_log(algorithm_, steps_, seed_, Path(tmp)), f"offline-{algorithm_}.jsonl")
    for algorithm_ in ALGORITHMS:
        write_golden(cycle_log(algorithm_), f"cycle-{algorithm_}.jsonl")
    print(f"wrote the golden logs in {HERE}", file=sys.stderr)
