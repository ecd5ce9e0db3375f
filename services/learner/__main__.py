"""``python -m services.learner`` (or ``manami run learner``): the interaction cycle on the bus, of one
robot (service.py), or of a fleet (host.py: ``--robots r1,r2`` or ``learner.discover``)."""

import threading

from services.common.config import Config
from services.common.service import end_process, service_main
from services.learner import host, service


def main(config: Config, stop: threading.Event) -> int:
    if config.robots or config.learner.discover:
        return host.main(config, stop)
    return service.main(config, stop)


if __name__ == "__main__":
    end_process(service_main("learner", main))
