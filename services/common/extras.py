"""Which optional extra of the manami package provides a module, for one line when it is missing.

``manami --help`` and every command's ``--help`` work in any install (a command imports its extra's
modules when it runs, not when its arguments are declared); running a command, or a service, whose
extra is not installed says which one to install instead of a traceback.
"""

from __future__ import annotations

#: top-level import name -> the extra (pyproject.toml's optional-dependencies) that installs it
EXTRA_OF_MODULE: dict[str, str] = {
    "scipy": "experiments",
    "matplotlib": "experiments",
    "statsmodels": "experiments",
    "jinja2": "experiments",
    "threadpoolctl": "experiments",
    "cryptography": "security",
    "mcap": "bus-tools",
    "foxglove": "foxglove",
    "starlette": "web",
    "uvicorn": "web",
    "websockets": "web",
    "pyaudio": "robot",
    "gpiozero": "robot",
    "cv2": "robot",
    "onnxruntime": "robot",
    "ai_edge_litert": "robot",
    "deepface": "robot",
}


def missing_extra(exc: ModuleNotFoundError, what: str) -> str | None:
    """One line for ``what`` (``manami analyze``) that could not import a module of an extra, else
    ``None`` (a module of no extra missing is a broken install: its traceback says more)."""
    module = (exc.name or "").partition(".")[0]
    extra = EXTRA_OF_MODULE.get(module)
    if extra is None:
        return None
    return f"{what} needs the {extra} extra ({module} is not installed): pip install 'manami[{extra}]'"
