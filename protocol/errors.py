"""The one error kind every layer shares: an error that trying again cannot fix."""

from __future__ import annotations


class Permanent(Exception):
    """Mixed into an error that a retry cannot fix: a bad setting, a file missing, foreign or made
    with other settings, a data folder another session holds. A service stops on one with one line
    and exit code 78 (EX_CONFIG of sysexits.h), and neither ``manami up`` nor systemd starts it again."""
