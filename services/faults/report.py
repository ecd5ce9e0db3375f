"""What a fault scenario found, and the one table ``manami faults`` prints."""

from __future__ import annotations

import statistics
from collections.abc import Iterable

import msgspec


class FaultReport(msgspec.Struct, kw_only=True):
    """One scenario's figures. ``steps_lost`` and ``steps_duplicated`` must be 0."""

    name: str
    faults_injected: int = 0
    steps_completed: int = 0
    steps_lost: int = 0
    steps_duplicated: int = 0
    bad_inputs_tried: int = 0
    bad_inputs_rejected: int = 0
    #: seconds from each fault's end (a restart, a link restored) until the session went on
    recovery_seconds: list[float] = []
    notes: str = ""


COLUMNS = ("scenario", "faults", "steps", "lost", "twice", "bad inputs", "rejected", "recovery median", "max")


def _seconds(values: list[float], pick: str) -> str:
    if not values:
        return "-"
    return f"{statistics.median(values) if pick == 'median' else max(values):.2f} s"


def table(reports: Iterable[FaultReport]) -> str:
    """The reports as one plain-text table, a total row, and each scenario's notes below it."""
    reports = list(reports)
    rows: list[tuple[str, ...]] = [
        (
            r.name,
            str(r.faults_injected),
            str(r.steps_completed),
            str(r.steps_lost),
            str(r.steps_duplicated),
            str(r.bad_inputs_tried),
            str(r.bad_inputs_rejected),
            _seconds(r.recovery_seconds, "median"),
            _seconds(r.recovery_seconds, "max"),
        )
        for r in reports
    ]
    every = [s for r in reports for s in r.recovery_seconds]
    rows.append(
        (
            "total",
            *(
                str(sum(getattr(r, f) for r in reports))
                for f in (
                    "faults_injected",
                    "steps_completed",
                    "steps_lost",
                    "steps_duplicated",
                    "bad_inputs_tried",
                    "bad_inputs_rejected",
                )
            ),
            _seconds(every, "median"),
            _seconds(every, "max"),
        )
    )
    widths = [max(len(row[i]) for row in (COLUMNS, *rows)) for i in range(len(COLUMNS))]

    def line(row: tuple[str, ...]) -> str:
        return "  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths)))

    out = [
        line(COLUMNS),
        "  ".join("-" * w for w in widths),
        *(line(row) for row in rows[:-1]),
        "  ".join("-" * w for w in widths),
        line(rows[-1]),
    ]
    notes = [f"{r.name}: {r.notes}" for r in reports if r.notes]
    return "\n".join(out + ([""] + notes if notes else []))
