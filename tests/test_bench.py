"""``python -m bench --help`` prints help and runs nothing; a name it does not know is an error; what
``bench.bus_step`` measures a step's CPU with."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import bench

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.process
def test_bench_help_lists_every_benchmark_and_runs_none():
    out = subprocess.run(
        [sys.executable, "-m", "bench", "--help"], capture_output=True, text=True, timeout=60, check=True, cwd=ROOT
    )
    names = [m.name for m in pkgutil.iter_modules(bench.__path__) if m.name != "common" and not m.name.startswith("_")]
    assert names and all(f"  {name} " in out.stdout for name in names), out.stdout
    assert "===" not in out.stdout  # no benchmark ran


@pytest.mark.process
def test_bench_names_an_unknown_benchmark():
    out = subprocess.run(
        [sys.executable, "-m", "bench", "no_such_bench"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert out.returncode == 2 and "no benchmark no_such_bench" in out.stderr


def test_step_count_reads_on_from_its_last_look(tmp_path):
    from bench.bus_step import StepCount

    log = tmp_path / "steps.jsonl"
    count = StepCount(log)
    assert count.look() == 0  # not written yet
    log.write_bytes(b"a\nb\n")
    assert count.look() == 2
    with log.open("ab") as out:
        out.write(b"c")  # a line half written
    assert count.look() == 2
    with log.open("ab") as out:
        out.write(b"\nd\n")
    assert count.look() == 4


BUSY = """
import sys, time
with open(sys.argv[1], "ab", buffering=0) as log:
    for _ in range(int(sys.argv[2])):
        start = time.process_time()
        while time.process_time() - start < 0.02:  # 20 ms of CPU a line
            pass
        log.write(b"step\\n")
"""


@pytest.mark.parametrize("lines, expected", [(40, "20 ms a line"), (8, "ended first")])
@pytest.mark.process
def test_cpu_a_step_of_a_process_that_burns_20_ms_a_line(tmp_path, lines, expected):
    import time

    from bench.bus_step import cpu_a_step

    log = tmp_path / "steps.log"
    busy = subprocess.Popen([sys.executable, "-c", BUSY, str(log), str(lines)])
    try:
        cpu = cpu_a_step({"busy": busy.pid}, log, 5, 35, lambda: busy.poll() is None, time.monotonic() + 60)
    finally:
        busy.wait(timeout=60)
    if expected == "ended first":
        assert cpu == {}
    else:  # about 30 lines of 20 ms; each end may be off by a clock tick and part of a line
        assert set(cpu) == {"busy"} and 18.5 <= cpu["busy"] <= 22.5, cpu
