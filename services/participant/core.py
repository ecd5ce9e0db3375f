"""The participant service's pure core: an action command in, the simulated person's response out."""

from __future__ import annotations

import msgspec

from protocol.catalogue import Catalogue
from protocol.messages import PROBE_STEP, ActionCommand, Emotion, ParticipantResponse
from services.participant.person import SimulatedPerson
from services.participant.settings import PersonParams


class ParticipantCore:
    def __init__(self, robot: str, catalogue: Catalogue, seed: int | None, params: PersonParams) -> None:
        self.robot = robot
        self.person = SimulatedPerson(catalogue, seed=seed, params=params)
        self.last_step = 0
        self.last: ParticipantResponse | None = None

    def respond(self, command: ActionCommand) -> ParticipantResponse | None:
        """The response to ``command``; ``None`` for a step already answered or an unknown action."""
        if command.step <= self.last_step or command.action.id not in self.person.catalogue.index_of:
            return None
        self.last_step = command.step
        response = self.person.respond(command.action.id)
        answer = ParticipantResponse(
            robot=self.robot,
            step=command.step,
            action=command.action.id,
            talk_seconds=response.talk_seconds,
            distance_cm=response.distance_cm,
            emotion=response.emotion,
            engagement=response.engagement,
        )
        self.last = answer
        return answer

    def stance(self) -> ParticipantResponse:
        """How the person stands between actions, for a presence probe (``PROBE_STEP``): as in their
        last response, or, before any, at their far distance with a neutral face. Nothing is drawn:
        the person's answers to the actions are the same with or without probes."""
        if self.last is not None:
            return msgspec.structs.replace(self.last, step=PROBE_STEP, talk_seconds=0.0)
        return ParticipantResponse(
            robot=self.robot,
            step=PROBE_STEP,
            action="",
            talk_seconds=0.0,
            distance_cm=self.person.params.far_cm,
            emotion=Emotion.NEUTRAL,
            engagement=0.0,
        )
