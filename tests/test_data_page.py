"""The manual's data page (docs/participants-data.md) lists every bus topic and every kind of file, so it
cannot go stale: each key of the service table (protocol/services.py) is a row whose message, sensitivity
tag, publishers and named listeners are the table's; each file name the code writes is in the Files table.
What a real study writes is held to the same table in tests/experiments/test_private_study.py."""

from __future__ import annotations

import re

import pytest

from protocol.services import BUS, listeners, matches, publishers
from tests.data_page import file_patterns, pattern, table, unlisted

TOPICS = table("### Bus topics")


def bus_keys() -> dict[str, set[str]]:
    """Every key a process of the bus names (no wildcard), with the messages on it ("" for a token)."""
    keys: dict[str, set[str]] = {}
    for spec in BUS:
        for _, flow in spec.flows():
            if not flow.wildcard:
                keys.setdefault(flow.key, set()).add(flow.message.__name__ if flow.message else "")
    return keys


def names(cell: str) -> list[str]:
    """The service names of a cell, leaving out what is in backticks or brackets."""
    plain = re.sub(r"`[^`]*`|\([^)]*\)", "", cell)
    return [word for word in re.split(r"[,\s]+", plain) if word]


def row_of(key: str) -> list[str]:
    """The row of ``key``: its own, else the one row of its kind (``<service>/status``)."""
    matching = [row for row in TOPICS if pattern(row[0].strip("`")).match(key)]
    (row,) = [row for row in matching if "<" not in row[0]] or matching
    return row


@pytest.mark.parametrize("key", sorted(bus_keys()))
def test_every_key_is_one_row_of_the_page_with_its_message_and_sensitivity(key) -> None:
    from protocol import messages

    row = row_of(key)  # exactly one
    (message,) = bus_keys()[key]
    if message:
        kind = getattr(messages, message)
        assert row[1:3] == [message, kind.sensitivity.value], row
    else:
        assert row[1:3] == ["liveliness token", "none"], row
    if "<" not in row[0]:  # a key of its own: its publishers and the services that hear it by name
        # by name: a subscription or get on the key; a token, every process that watches tokens it covers
        hearing = {
            s.name
            for s in BUS
            for part, f in s.flows()
            if (part in ("subscribes", "asks") and f.key == key) or (part == "watches" and matches(f.key, key))
        }
        putting = [s.name for s in BUS if any(f.key == key for f in (*s.publishes, *s.answers, *s.tokens))]
        assert names(row[4]) == putting and {s.name for s in publishers(key, BUS)} <= set(putting), row
        assert set(names(row[5])) == hearing and {s.name for s in listeners(key, BUS)} <= hearing, row


def test_every_row_of_the_page_is_a_key_of_the_bus() -> None:
    keys = bus_keys()
    assert len(TOPICS) >= 20
    for row in TOPICS:
        assert any(pattern(row[0].strip("`")).match(key) for key in keys), row


def test_raw_media_are_the_tagged_types() -> None:
    from protocol.messages import RAW_MEDIA_TYPES

    assert {row[1] for row in TOPICS if row[2] == "raw_media"} == {kind.__name__ for kind in RAW_MEDIA_TYPES}


def test_the_files_table_names_every_kind_of_file_the_code_writes() -> None:
    from services.experiments.erasure import DERIVED, ERASURE_FILE, KEY_ENTRY, MANIFEST
    from services.experiments.questionnaire import FILE_NAME
    from services.experiments.study import PARTICIPANT_FILE, SESSION_FILE
    from services.learner.folderlock import LOCK_FILE
    from services.up.command import SUMMARY_FILE

    rows = table("### Files")
    assert all(len(row) == 5 and row[4].startswith(("0600", "keys 0600")) for row in rows), rows
    study = (
        [f"<study>/{name}" for name in (FILE_NAME, ERASURE_FILE, *DERIVED)]
        + [f"<study>/P-7KQ3/{name}" for name in (PARTICIPANT_FILE, SESSION_FILE, LOCK_FILE)]
        + [
            f"<study>/P-7KQ3/A-frac/{name}"
            for name in (
                "steps-frac.jsonl",
                "learner-frac.json",
                SUMMARY_FILE,
                LOCK_FILE,
                "logs/learner.log",
                "steps-frac.after-step-12.jsonl",
                "learner-frac.json.damaged-1766272200",
            )
        ]
        + [
            "<study>/P-7KQ3/A-frac.interrupted-20261220T231000/logs/router.log",
            "<study>/recordings/P-7KQ3.mcap",
            "<data>/steps-frac.jsonl",
            "<data>/logs/vision.log",
            f"<data>/{SUMMARY_FILE}",
        ]
    )
    assert unlisted(study) == []
    text = " ".join(cell for row in rows for cell in row)
    assert MANIFEST in text and KEY_ENTRY in text and "--key-file" in text
    from protocol.tls import CA_FILE, CERT_FILE, KEY_FILE
    from services.certs.command import ACCESS_CONTROL_FILE, CA_KEY_FILE

    tls = ["<tls>/ca/" + CA_KEY_FILE, "<tls>/ca/" + CA_FILE, "<tls>/router/" + ACCESS_CONTROL_FILE]
    assert unlisted(tls + [f"<tls>/robots/r1/audio/{name}" for name in (CA_FILE, CERT_FILE, KEY_FILE)]) == []
    # a name no file has is matched by no row: the patterns are not catch-alls
    assert unlisted(["<study>/P-7KQ3/A-frac/notes.txt", "<study>/names.csv"]) == [
        "<study>/P-7KQ3/A-frac/notes.txt",
        "<study>/names.csv",
    ]
    assert len(file_patterns()) > 25
