"""A learner's table as NumPy sees it, read-only.

Its own module so that NumPy is imported only when a table is asked for: the learner works on
Python lists, and the learner service, which never asks, stays without NumPy's 14 MiB.
"""

from __future__ import annotations

from typing import Any, NoReturn

import numpy as np


class ReadOnlyTable(np.ndarray[Any, np.dtype[np.float64]]):
    """A learner's table as NumPy sees it: writes raise and say how to set the table instead."""

    setter: str = "the learner's setter"

    def __setitem__(self, key: Any, value: Any) -> None:
        if not self.flags.writeable:
            _read_only(self.setter)
        super().__setitem__(key, value)


def _read_only(setter: str) -> NoReturn:
    raise ValueError(f"this table is read-only (a snapshot of the learner's); set it with {setter}")


def read_only(rows: list[list[float]], setter: str) -> ReadOnlyTable:
    table = np.array(rows, dtype=float).view(ReadOnlyTable)
    table.setter = setter
    table.flags.writeable = False
    return table
