"""``python -m services.learner`` (or ``manami run learner``): the interaction cycle on the bus, of one
robot (service.py), or of a fleet (host.py: ``--robots r1,r2`` or ``learner.discover``)."""

import threading

from services.common.service import end_process
from services.learner import host, service
from services.learner.host import LearnerConfig


def main(config: LearnerConfig, stop: threading.Event) -> int:
    if config.robots or config.learner.discover:
        return host.main(config, stop)
    return service.main(config, stop)


if __name__ == "__main__":
    from services.run import service_main  # python -m services.learner is an entry point, manami run learner's

    end_process(service_main("learner", main))
