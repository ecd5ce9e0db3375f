"""One simulated participant against one learner for N steps, in one process."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import msgspec

from protocol.catalogue import Catalogue, load_catalogue
from protocol.steplog import describe_step
from services.learner.algorithms import make_learner
from services.learner.params import LearnerParams
from services.learner.step import settle_step
from services.learner.store import SessionStore
from services.participant.person import SimulatedPerson
from services.participant.settings import PersonParams


class SessionSummary(msgspec.Struct, frozen=True):
    algorithm: str
    steps: int
    mean_reward: float
    mean_talk_seconds: float
    forgets: int
    seconds: float
    log_path: str
    state_path: str


def run_offline_session(
    algorithm: str = "frac",
    steps: int = 30,
    seed: int = 0,
    data_dir: str | Path = "data/sim",
    catalogue: Catalogue | None = None,
    params: LearnerParams | None = None,
    person: PersonParams | None = None,
    person_seed: int | None = None,
    durable: bool = False,
    checkpoint_every: int = 0,
    on_step: Callable[[str], None] | None = None,
    participant: SimulatedPerson | None = None,
) -> SessionSummary:
    """Run a session; the step log and the learner state go to ``data_dir``.

    The learner state is saved atomically at the end, and every ``checkpoint_every`` steps when it is
    not 0 (a save costs about 0.1 ms on ext4, more than a step; the robot's learner saves every step).
    ``durable`` adds fsync to it and to the log. A folder that already holds this
    session's state resumes it; the person is then new (its boredom is not saved) unless
    ``participant`` is given (one already taken through the logged steps).
    """
    if steps < 0 or checkpoint_every < 0:
        raise ValueError(f"steps ({steps}) and checkpoint_every ({checkpoint_every}) must be 0 or more")
    catalogue = catalogue or load_catalogue()
    folder = Path(data_dir)
    store = SessionStore(folder, algorithm, durable=durable)
    learner, _ = store.open(make_learner(algorithm, catalogue=catalogue, params=params, seed=seed))
    if participant is None:
        participant = SimulatedPerson(catalogue, seed=seed + 1 if person_seed is None else person_seed, params=person)
    total_reward = total_talk = 0.0
    forgets = done = 0
    started = time.perf_counter()
    with store:
        try:
            for done in range(1, steps + 1):
                choice = learner.choose(learner.state)
                response = participant.respond(choice.action)
                record = settle_step(learner, choice, response.talk_seconds, response.distance_cm, response.emotion)
                store.commit(learner, record, save=bool(checkpoint_every) and done % checkpoint_every == 0)
                total_reward += record.reward
                total_talk += response.talk_seconds
                forgets += record.forgot
                if on_step is not None:
                    on_step(describe_step(record, catalogue.categories))
        finally:
            store.save(learner)
    return SessionSummary(
        algorithm=algorithm,
        steps=done,
        mean_reward=total_reward / done if done else 0.0,
        mean_talk_seconds=total_talk / done if done else 0.0,
        forgets=forgets,
        seconds=time.perf_counter() - started,
        log_path=str(store.log_path),
        state_path=str(store.checkpointer.path),
    )
