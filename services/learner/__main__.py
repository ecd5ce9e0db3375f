"""``python -m services.learner`` (or ``manami run learner``): the interaction cycle on the bus."""

from services.common.service import end_process, service_main
from services.learner.service import main

if __name__ == "__main__":
    end_process(service_main("learner", main))
