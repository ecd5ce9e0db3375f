"""What a robot is deployed with, shipped inside the package so an installed manami finds it.

The files the code reads at run time (the action catalogue, the Zenoh configs and their access
control) and the configs an operator starts from (``manami.toml``, ``robot.toml``, ``pc.toml``) are
package data of this package: in a checkout they are the files in ``deploy/``, in a wheel the copies
installed beside this module. ``packaged`` finds them through ``importlib.resources``, not through
the checkout's layout. The rest of ``deploy/`` (Docker, systemd, setup scripts) is not packaged.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def packaged(*parts: str) -> Path:
    """The path of the packaged file ``deploy/<parts...>`` (e.g. ``packaged("zenoh", "router-tls.json5")``)."""
    resource = files(__name__).joinpath(*parts)
    if not isinstance(resource, Path):
        # only a zipped install (zipimport) lacks real files; the zenoh and TOML readers need a path
        raise RuntimeError(f"manami's {'/'.join(parts)} is inside an archive ({resource}); install manami unzipped")
    return resource
