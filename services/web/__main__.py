"""``python -m services.web`` (or ``manami run web``): the avatar page and the console."""

from __future__ import annotations

import sys

from services.common.service import service_main
from services.web.service import main

if __name__ == "__main__":
    sys.exit(service_main("web", main))
