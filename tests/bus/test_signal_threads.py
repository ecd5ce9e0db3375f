"""A SIGTERM the kernel hands to a thread other than the main one (zenoh's, say) still stops a service.

Python runs a signal's handler on the main thread only, and a signal delivered to another thread
interrupts no lock wait of the main one: a main thread in an untimed ``stop.wait()`` never ran it (a
participant went on 30 s after its SIGTERM, twice in loaded runs). Here the signal goes to each thread
of the process in turn but the main one, by ``tgkill``, as the kernel may deliver it.
"""

from __future__ import annotations

import ctypes
import os
import signal

import pytest

from services.testing import TestRobot, wait_until

pytestmark = pytest.mark.process


def tgkill(pid: int, tid: int, signum: int) -> None:
    if ctypes.CDLL(None, use_errno=True).tgkill(pid, tid, signum) != 0:
        raise OSError(ctypes.get_errno(), f"tgkill({pid}, {tid}) failed")


def other_threads(pid: int) -> list[int]:
    return sorted(int(tid) for tid in os.listdir(f"/proc/{pid}/task") if int(tid) != pid)


@pytest.mark.parametrize("name", ["participant", "router"])
def test_a_sigterm_given_to_another_thread_ends_the_service_with_exit_code_0(robot: TestRobot, name: str) -> None:
    process = robot.processes[0] if name == "router" else robot.start(name)
    pid = process.popen.pid
    threads = other_threads(pid)
    assert threads, f"{name} runs no thread but its main one"
    tgkill(pid, threads[-1], signal.SIGTERM)  # the newest: one of zenoh's, not the stop watcher
    wait_until(lambda: process.popen.poll() is not None, 10, f"{name} to end after a SIGTERM to thread {threads[-1]}")
    assert process.popen.returncode == 0, process.log_text()
