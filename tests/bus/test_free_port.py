"""``free_port`` picks below the kernel's ephemeral range, never the same port twice in a row, and
never one that something holds: a port the kernel picks for a bind to port 0 is one that any
process's next outgoing connection may take before the test's process binds it."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from services.up import processes
from services.up.processes import ephemeral_ports, free_port, picked_ports


@pytest.mark.parametrize(
    ("text", "expected"),
    [("32768\t60999\n", range(32768, 61000)), ("10000 20000", range(10000, 20001)), ("garbage", range(32768, 61000))],
)
def test_the_ephemeral_range_is_read_from_the_kernels_setting(tmp_path: Path, text: str, expected: range) -> None:
    setting = tmp_path / "ip_local_port_range"
    setting.write_text(text)
    assert ephemeral_ports(setting) == expected


def test_a_missing_setting_is_linuxs_default(tmp_path: Path) -> None:
    assert ephemeral_ports(tmp_path / "absent") == range(32768, 61000)


@pytest.mark.parametrize(
    ("ephemeral", "expected"),
    [
        (range(32768, 61000), range(20768, 32768)),  # Linux's default: the 12,000 ports below it
        (range(13024, 20001), range(1024, 13024)),  # just room below
        (range(10000, 20001), range(20001, 32001)),  # too low to leave room: above it
        (range(10000, 60000), range(60000, 65536)),  # above it, up to the last port
    ],
)
def test_the_picked_ports_are_outside_the_ephemeral_range(ephemeral: range, expected: range) -> None:
    picked = picked_ports(ephemeral)
    assert picked == expected
    assert not set(picked) & set(ephemeral)


def test_free_ports_are_outside_the_ephemeral_range_distinct_and_bindable() -> None:
    ephemeral = ephemeral_ports()
    ports = [free_port() for _ in range(200)]
    assert len(set(ports)) == 200
    assert not [port for port in ports if port in ephemeral]
    for port in ports[:5]:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", port))


def test_a_held_port_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    with socket.socket() as held, socket.socket() as other:
        held.bind(("127.0.0.1", 0))
        other.bind(("127.0.0.1", 0))
        port, free = held.getsockname()[1], other.getsockname()[1]
        other.close()
        monkeypatch.setattr(processes, "_PICKED", (port, free))
        monkeypatch.setattr(processes, "_next_pick", [0])
        assert free_port() == free


def test_no_free_port_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        monkeypatch.setattr(processes, "_PICKED", (port,))
        with pytest.raises(RuntimeError, match=rf"^no free TCP port on loopback \(tried {port} to {port}\)$"):
            free_port()
