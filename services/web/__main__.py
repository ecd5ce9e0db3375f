"""``python -m services.web`` (or ``manami run web``): the avatar page and the console."""

from __future__ import annotations

from services.common.service import end_process
from services.web.service import main

if __name__ == "__main__":
    from services.run import service_main  # python -m services.web is an entry point, manami run web's

    end_process(service_main("web", main))
