"""The simulated participant: a person model that responds to actions and gets bored."""

from services.participant.person import PersonParams, Response, SimulatedPerson

__all__ = ["PersonParams", "Response", "SimulatedPerson"]
