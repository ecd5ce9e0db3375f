"""The ``manami`` command loads only the module of the command it runs."""

import subprocess
import sys

import pytest

from services.cli import COMMANDS
from services.common.extras import missing_extra

HEAVY = ("scipy", "matplotlib", "cv2", "onnxruntime", "cryptography", "services.experiments")


@pytest.mark.parametrize("command", ["run", "up", "sim", "echo"])
@pytest.mark.process
def test_a_command_imports_only_its_own_module(command):
    probe = (
        "import sys, services.cli as cli\n"
        f"try:\n    cli.main([{command!r}, '--help'])\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
        f"print(sorted(n for n, (m, _) in cli.COMMANDS.items() if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    heavy, loaded = out.stdout.strip().splitlines()[-2:]
    assert heavy == "[]"
    assert loaded == repr([command])


@pytest.mark.process
def test_help_lists_every_command():
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "--help"], capture_output=True, text=True, timeout=60, check=True
    )
    for name in COMMANDS:
        assert name in out.stdout


def manami(*args: str, **kwargs) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, timeout=60, **kwargs
    )


@pytest.mark.process
def test_a_flag_a_command_does_not_take_is_refused_by_that_command_with_a_hint():
    result = manami("run", "learner", "--paced")
    assert result.returncode == 2
    assert result.stderr.startswith("usage: manami run ")  # the command's usage, not the top level's
    assert "manami run: error: unrecognized arguments: --paced\n" in result.stderr
    assert (
        "--paced is a `manami up` flag; for one service: `manami run participant --set participant.paced=true`"
        in result.stderr
    )
    other = manami("echo", "learner/step", "--bogus")
    assert other.returncode == 2 and "manami echo: error: unrecognized arguments: --bogus" in other.stderr


@pytest.mark.parametrize("running", [True, False])
def test_a_service_with_nothing_to_connect_to_says_so_and_where_the_router_is(running):
    import socket

    from services.config import load_config
    from services.run import alone_hint

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        if running:
            listener.listen()
        endpoint = f"tcp/127.0.0.1:{listener.getsockname()[1]}"
        config = load_config(overrides={"router.listen": [endpoint]}, environ={})
        hint = alone_hint("audio", config)
    assert hint is not None and hint.startswith("manami run audio: no --connect (bus.connect is empty)")
    if running:
        assert hint.endswith(f"a router is running on this machine: add --connect {endpoint}")
    else:
        assert f"would be at {endpoint} (router.listen), and none answers there now" in hint
    assert alone_hint("router", config) is None
    assert alone_hint("audio", load_config(overrides={"bus.connect": [endpoint]}, environ={})) is None


@pytest.mark.parametrize(("command", "flag"), [("up", "--algorithm"), ("sim", "--algorithm"), ("experiment", "run")])
@pytest.mark.process
def test_every_help_lists_the_registered_algorithms(command, flag):
    from services.learner.registry import REGISTRY

    argv = [command, "run", "--help"] if flag == "run" else [command, "--help"]
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", *argv], capture_output=True, text=True, timeout=60, check=True
    ).stdout
    text = "".join(out.split())  # argparse wraps lines, also at hyphens
    for name, entry in REGISTRY.items():
        assert "".join(f"{name}: {entry.description}".split()) in text, name


#: a SIGTERM handled inside a weakref callback, where Python swallows what a callback raises (as
#: importlib's module-lock callbacks do while a service is still importing): first with a handler that
#: raises SystemExit (swallowed: the process goes on), then with `manami run`'s start-up handler
STOPPED_WHILE_IMPORTING = """
import os, signal, weakref
from services.cli import _exit_while_starting

def stopped_inside_a_callback(handler):
    signal.signal(signal.SIGTERM, handler)
    class Lock: pass
    lock = Lock()
    def callback(_):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100_000): pass  # the handler runs here, inside the callback
    ref = weakref.ref(lock, callback)
    del lock

def raise_system_exit(signum, frame):
    raise SystemExit(0)

stopped_inside_a_callback(raise_system_exit)
print("SystemExit was swallowed", flush=True)
print("starting", end="")  # not flushed: the handler flushes it
stopped_inside_a_callback(_exit_while_starting)
print(": went on after its stop")
"""


@pytest.mark.process
def test_a_service_stopped_while_importing_ends_with_0_even_where_an_exception_would_be_swallowed():
    """services/cli.py ends a `manami run` process stopped before its own handler with os._exit(0)
    (commit c3d4736): a SystemExit raised inside importlib's weakref callback was ignored, and the
    service started after its stop."""
    out = subprocess.run([sys.executable, "-c", STOPPED_WHILE_IMPORTING], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "SystemExit was swallowed\nstarting"
    assert out.stderr.count("Exception ignored") == 1  # the first handler's only


@pytest.mark.parametrize(
    ("module", "command_module", "extra"),
    [
        ("cryptography", "services.certs.command", "security"),
        ("cryptography", "services.experiments.command_participants", "experiments"),
        ("cryptography", "services.faults.command", "security"),  # no extra of its own: the module's first
        ("scipy", "services.certs.command", "experiments"),  # the command's extra does not install it
    ],
)
def test_a_missing_module_of_several_extras_is_named_with_the_command_s_own(module, command_module, extra):
    missing = ModuleNotFoundError(f"No module named {module!r}", name=f"{module}.sub")
    assert missing_extra(missing, "manami x", command_module) == (
        f"manami x needs the {extra} extra ({module} is not installed): pip install 'manami[{extra}]'"
    )
    assert missing_extra(ModuleNotFoundError("No module named 'numpyy'", name="numpyy"), "manami x") is None
