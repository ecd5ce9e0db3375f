"""The participant service's pure core: an action command in, the simulated person's response out."""

from __future__ import annotations

from protocol.catalogue import Catalogue
from protocol.messages import ActionCommand, ParticipantResponse
from services.participant.person import SimulatedPerson
from services.participant.settings import PersonParams


class ParticipantCore:
    def __init__(self, robot: str, catalogue: Catalogue, seed: int | None, params: PersonParams) -> None:
        self.robot = robot
        self.person = SimulatedPerson(catalogue, seed=seed, params=params)
        self.last_step = 0

    def respond(self, command: ActionCommand) -> ParticipantResponse | None:
        """The response to ``command``; ``None`` for a step already answered or an unknown action."""
        if command.step <= self.last_step or command.action.id not in self.person.catalogue.index_of:
            return None
        self.last_step = command.step
        response = self.person.respond(command.action.id)
        return ParticipantResponse(
            robot=self.robot,
            step=command.step,
            action=command.action.id,
            talk_seconds=response.talk_seconds,
            distance_cm=response.distance_cm,
            emotion=response.emotion,
            engagement=response.engagement,
        )
