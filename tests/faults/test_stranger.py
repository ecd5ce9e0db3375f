"""The "stranger" fault scenario for real: a robot's router over mutual TLS with the generated ACL in one
network namespace, strangers on the "Wi-Fi" in another; ``manami faults stranger`` prints a row per
refused attempt. One run of a few seconds: every attempt of every stranger, and the rightful traffic
beside them (the PC on the same Wi-Fi, the robot's own services) that gets through."""

from __future__ import annotations

import json
import subprocess
import sys

import msgspec
import pytest

from services.faults.report import FaultReport
from services.faults.session import PROBLEM
from services.testing import ROOT, TwoHosts

pytestmark = pytest.mark.netns

QUICK = 3  # messages of each kind in quick mode
#: (attempt, what it tried): puts of each kind, the frames and readings r1 sent while it listened, the
#: learner host's six (two tokens, a liveliness watch, a status get, a response get, a liveliness get)
ATTEMPTS = [("action", QUICK), ("stop/pause", 2 * QUICK), ("readings", 2 * QUICK), ("listens", 3 * QUICK),
            ("learner", 6)]  # fmt: skip
STRANGERS = ["no-cert", "other-ca", "r2-cert"]


def test_strangers_on_the_wifi_get_nothing_in_or_out_and_each_refusal_is_a_row(tmp_path) -> None:
    out = tmp_path / "faults.json"
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "faults", "stranger", "--quick", "--json", str(out), "--work",
         str(tmp_path / "work")],
        capture_output=True,
        text=True,
        timeout=100,
        cwd=ROOT,
    )  # fmt: skip
    reports = msgspec.convert(json.loads(out.read_text()), list[FaultReport])
    if TwoHosts.unavailable():
        assert result.returncode == 0 and "stranger: skipped: " in result.stdout
        pytest.skip(reports[0].notes)
    assert result.returncode == 0, result.stdout + result.stderr
    expected = [(f"stranger {s}: {a}", tried) for s in STRANGERS for a, tried in ATTEMPTS]
    assert [(r.name, r.bad_inputs_tried) for r in reports] == expected
    for report in reports:
        assert report.faults_injected == 1 and report.bad_inputs_rejected == report.bad_inputs_tried, report.notes
        assert ": refused (" in report.notes and PROBLEM not in report.notes, report.notes
    notes = {r.name: r.notes for r in reports}
    assert notes["stranger no-cert: stop/pause"].startswith(
        "without a certificate, puts a stop and a pause: refused (its peer never linked: the router ended every"
        " TLS handshake; its client over tls was refused at once, its client over tcp was refused at once)"
    )
    assert "its peer never linked" in notes["stranger other-ca: learner"]
    assert "grants r2's identities r2's keys only" in notes["stranger r2-cert: listens"]
    # the rightful traffic beside the strangers got through, every message of it
    assert (
        f"the PC's {QUICK} actions and {QUICK} pauses and the console's {QUICK} stops reached motion"
        in notes["stranger no-cert: action"]
    )
    assert "its status get had 1 reply, its liveliness get found the voice" in notes["stranger no-cert: action"]
    lines = result.stdout.splitlines()
    assert lines[0].split()[:4] == ["scenario", "faults", "steps", "lost"]
    assert any(line.startswith("stranger r2-cert: stop/pause ") for line in lines)
    assert lines[len(expected) + 3].split()[:7] == ["total", "15", "0", "0", "0", "90", "90"]
    assert not [n for n in (tmp_path / "work").iterdir() if n.name.startswith("mn")]
