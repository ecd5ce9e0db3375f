"""Which optional extra of the manami package provides a module, for one line when it is missing.

``manami --help`` and every command's ``--help`` work in any install (a command imports its extra's
modules when it runs, not when its arguments are declared); running a command, or a service, whose
extra is not installed says which one to install instead of a traceback.
"""

from __future__ import annotations

#: top-level import name -> the extras (pyproject.toml's optional-dependencies) that install it; the
#: first is named unless the command's own extra (``EXTRA_OF_PACKAGE``) is another of them
EXTRA_OF_MODULE: dict[str, tuple[str, ...]] = {
    "scipy": ("experiments",),
    "matplotlib": ("experiments",),
    "statsmodels": ("experiments",),
    "jinja2": ("experiments",),
    "threadpoolctl": ("experiments",),
    # manami certs (and the TLS tools); the study commands' encryption at rest (experiment init --encrypt)
    "cryptography": ("security", "experiments"),
    "mcap": ("bus-tools",),
    "foxglove": ("foxglove",),
    "starlette": ("web",),
    "uvicorn": ("web",),
    "websockets": ("web",),
    "pyaudio": ("robot",),
    "gpiozero": ("robot",),
    "cv2": ("robot",),
    "onnxruntime": ("robot",),
    "ai_edge_litert": ("robot",),
    "deepface": ("robot",),
}

#: the extra the commands of a package are installed with (services/cli.py's ``COMMANDS`` modules)
EXTRA_OF_PACKAGE: dict[str, str] = {
    "services.experiments": "experiments",
    "services.certs": "security",
}


def command_extra(command_module: str) -> str | None:
    """The extra of the command whose module is ``command_module`` (``services.certs.command``), if any."""
    return next(
        (extra for package, extra in EXTRA_OF_PACKAGE.items() if command_module.startswith(package + ".")), None
    )


def missing_extra(exc: ModuleNotFoundError, what: str, command_module: str = "") -> str | None:
    """One line for ``what`` (``manami analyze``, run by ``command_module``) that could not import a
    module of an extra, else ``None`` (a module of no extra missing is a broken install: its traceback
    says more). A module of several extras is named with the command's own."""
    module = (exc.name or "").partition(".")[0]
    extras = EXTRA_OF_MODULE.get(module)
    if not extras:
        return None
    own = command_extra(command_module)
    extra = own if own in extras else extras[0]
    return f"{what} needs the {extra} extra ({module} is not installed): pip install 'manami[{extra}]'"
