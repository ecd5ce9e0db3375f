"""``python -m services.learner`` (or ``manami run learner``): the interaction cycle on the bus."""

import sys

from services.common.service import service_main
from services.learner.service import main

if __name__ == "__main__":
    sys.exit(service_main("learner", main))
