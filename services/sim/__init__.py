"""Offline sessions: a learner and a simulated participant in one process, no bus."""

from services.sim.offline import SessionSummary, run_offline_session

__all__ = ["SessionSummary", "run_offline_session"]
