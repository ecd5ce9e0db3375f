"""The web service's settings (config section ``[web]``): composed into the robot's Config by
services/config.py. Pure: no bus, no server."""

from __future__ import annotations

from typing import Annotated, Protocol

import msgspec

from services.common.config import RobotConfig


class WebSettings(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The avatar page and the console. ``listen`` is loopback unless told otherwise; ``token`` (the
    console's) and ``avatar_token`` (the avatar page's) "" make a new random one at each start
    (printed, like Jupyter's)."""

    listen: str = "127.0.0.1:8080"
    token: str = ""
    avatar_token: str = ""
    #: addresses other than ``listen`` that the pages are opened at, as a browser's Origin names them
    #: (``https://robot.example.org``: a TLS proxy in front); the sockets refuse every other site's page
    origins: tuple[Annotated[str, msgspec.Meta(pattern=r"^https?://[^/?#@]+$")], ...] = ()
    voices_dir: str = "voices"  # the voice files the avatar page plays (voice.options.voices_dir)
    fps: Annotated[float, msgspec.Meta(gt=0, le=30)] = 5.0  # camera frames a second from the page
    frame_width: Annotated[int, msgspec.Meta(ge=80, le=640)] = 320
    frame_height: Annotated[int, msgspec.Meta(ge=60, le=480)] = 240
    jpeg_quality: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.7
    #: the avatar page opens the camera (false: a participant with no camera consent, set by
    #: `manami up --consent`; the page asks for the microphone alone and a frame it sends is refused)
    camera: bool = True


class WebConfig(RobotConfig, Protocol):
    """What the web service reads of the configuration."""

    @property
    def web(self) -> WebSettings: ...
