"""The one way manami writes: 0600 files and 0700 folders whatever the umask (services/common/private_files.py)."""

import os
import stat
from pathlib import Path

import pytest

from services.common.private_files import open_private, private_folder, write_private
from services.testing import not_private, umask

#: a usual umask, none at all, and one that takes the owner's own write bit away
UMASKS = [0o022, 0o000, 0o277]


def mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("mask", UMASKS, ids=lambda m: f"umask-{m:03o}")
def test_every_writer_makes_0600_files_in_0700_folders(tmp_path, mask):
    with umask(mask):
        private_folder(tmp_path / "study" / "P01")
        write_private(tmp_path / "study" / "P01" / "session.json", b"{}\n", durable=True)
        write_private(tmp_path / "report" / "deep" / "report.html", "<html>")  # folders made on the way
        with open_private(tmp_path / "logs" / "web.log", "ab") as log:
            log.write(b"line\n")
        with open_private(tmp_path / "logs" / "web.log", "a") as log:
            log.write("another\n")
        with open_private(tmp_path / "recording.mcap", "wb") as recording:
            recording.write(b"\x89MCAP")
    assert not_private(*(tmp_path / name for name in ("study", "report", "logs", "recording.mcap"))) == []
    assert (tmp_path / "logs" / "web.log").read_text() == "line\nanother\n"
    assert (tmp_path / "report" / "deep" / "report.html").read_text() == "<html>"
    assert [p.name for p in (tmp_path / "study" / "P01").iterdir()] == ["session.json"]  # no temporary left


def test_a_folder_that_exists_is_left_as_it_is_and_only_the_missing_ones_are_made(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o755)  # the user's own folder (or /tmp): not ours to change
    with umask(0o022):
        private_folder(shared / "study" / "P01")
    assert mode(shared) == 0o755
    assert not_private(shared / "study") == []


def test_a_file_written_before_with_wider_bits_is_tightened_when_written_again(tmp_path):
    old = tmp_path / "steps-frac.jsonl"
    old.write_bytes(b"1\n")
    os.chmod(old, 0o644)  # as an older manami left it
    with open_private(old, "ab") as log:
        log.write(b"2\n")
    assert mode(old) == 0o600 and old.read_bytes() == b"1\n2\n"
    summary = tmp_path / "session-summary.json"
    summary.write_text("{}")
    os.chmod(summary, 0o644)
    write_private(summary, "{}\n")
    assert mode(summary) == 0o600


def test_a_device_is_written_to_and_not_chmodded():
    before = mode(Path(os.devnull))
    with open_private(os.devnull, "wb") as null:
        null.write(b"nothing")
    assert mode(Path(os.devnull)) == before


def test_a_mode_that_does_not_write_is_refused(tmp_path):
    with pytest.raises(ValueError, match="open_private: mode 'rb' is not one of wb, ab, w, a"):
        open_private(tmp_path / "x", "rb")  # type: ignore[arg-type]
