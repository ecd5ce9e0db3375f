"""``manami up``: the robot as separate processes on loopback, a Zenoh router included.

By default every service runs with its simulated back-end and the simulated participant, the steps
are shown from the step log as they come (``services/up/view.py``: a line a step at a human pace, one
live status line when faster), and everything stops after ``--steps N`` (or ``--duration``, or
Ctrl-C) with a closing summary, leaving the step log, the learner state and each service's log in
``--data DIR``.
``--only`` runs part of the robot: e.g. the sensors and actuators with the router on the robot,
``--only router,audio,range,vision,motion,voice,participant --listen tcp/0.0.0.0:7447``, and the
learner elsewhere, ``manami run learner --connect tcp/ROBOT:7447`` (or ``manami up --only learner
--connect ...``).

``--body browser``: the robot's body is a web page. The sensors and actuators run with their
browser back-ends, the web service serves the avatar page and the console, and there is no
simulated participant; the session begins when an avatar page connects. The two addresses are
printed on lines that begin ``avatar: `` and ``console: `` (the console's carries its token).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from protocol.catalogue import load_catalogue
from protocol.tls import CERT_FILE, require_tls_endpoints
from services.common.config import add_config_arguments, config_from_args, overrides_from_args
from services.learner.algorithms import ALGORITHMS, algorithm_help
from services.learner.steplog import StepTail
from services.learner.store import SessionStore
from services.web.core import new_token, parse_listen
from services.up.launcher import ORDER, Launcher
from services.up.processes import connect_endpoint
from services.up.view import SessionSummary, StepView


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument(
        "--algorithm", choices=list(ALGORITHMS), metavar="NAME",
        help=f"learner (learner.algorithm; default frac): {algorithm_help()}",
    )
    parser.add_argument("--steps", type=int, help="stop after N steps (learner.steps; 0: until Ctrl-C)")
    parser.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this long (learner.duration)")
    parser.add_argument("--data", metavar="DIR", help="step log, learner state and service logs (learner.data)")
    parser.add_argument("--only", metavar="SERVICES", help=f"comma-separated subset of {','.join(ORDER)}")
    parser.add_argument("--listen", metavar="ENDPOINT", help="the router's endpoint (router.listen)")
    parser.add_argument("--connect", metavar="ENDPOINT", help="use the router at ENDPOINT instead of starting one")
    parser.add_argument("--paced", action="store_true", help="the simulated participant answers in real time")
    parser.add_argument(
        "--body", choices=BODIES, default="simulated",
        help="simulated (default): the simulated participant; browser: a web page is the robot's body (camera,"
             " microphone, arms, voice) and the console watches and steers the session (web.listen)",
    )
    parser.add_argument(
        "--tls", metavar="DIR",
        help="mutual TLS and the router's access control: DIR is what `manami certs --out DIR` made (robot/ for"
             " the router and the robot's services, pc/ for the learner) or one identity's folder, for every"
             " service started; the endpoints must then be tls/ (--listen tls/127.0.0.1:7447)",
    )


BODIES = ("simulated", "browser")
#: the services whose back-end is the avatar page with --body browser
BROWSER_SERVICES = ("audio", "range", "vision", "motion", "voice")


def browser_body(services: list[str], token: str) -> tuple[list[str], dict[str, Any]]:
    """The services and overrides of ``--body browser``: no participant, the web service, browser
    back-ends, and a learner that begins when an avatar page connects."""
    chosen = [s for s in services if s != "participant"]
    if "web" not in chosen:
        chosen.append("web")
    overrides: dict[str, Any] = {f"{name}.backend": "browser" for name in BROWSER_SERVICES}
    overrides |= {"learner.begin_with": ["avatar"], "web.token": token}
    return chosen, overrides


class Terminated(KeyboardInterrupt):
    """SIGTERM: stop as Ctrl-C does, and say which it was."""


def _stop_on_sigterm(signum: int, frame: object) -> None:
    raise Terminated


def forward_learner_lines(stdout: IO[bytes] | None, console: Any) -> threading.Thread | None:
    """Pass the learner's lines to ``console`` except its step lines (shown from the step log)."""
    if stdout is None:
        return None

    def forward() -> None:
        try:
            for raw in stdout:
                line = raw.decode(errors="replace").rstrip("\n")
                if not line.startswith("step "):
                    console.print(line, markup=False, highlight=False, soft_wrap=True)
        except (ValueError, OSError):  # the pipe closed as the learner was stopped
            pass

    thread = threading.Thread(target=forward, name="learner-lines", daemon=True)
    thread.start()
    return thread


def _report_exit(name: str, code: int, log_dir: Path, lines: int = 5) -> None:
    """Say that a service ended by itself, with the end of its log (where its error is)."""
    log = log_dir / f"{name}.log"
    tail = log.read_text(errors="replace").splitlines()[-lines:] if log.exists() else []
    print(f"manami up: {name} ended with exit code {code}; the end of {log}:", file=sys.stderr)
    for line in tail:
        print(f"    {line}", file=sys.stderr)


def tls_identities(folder: str, services: list[str], robot: str = "") -> dict[str, dict[str, Any]]:
    """``bus.tls.dir`` for each service: ``folder``'s robot/ or pc/ (the learner's), or ``folder`` itself.

    A fleet's folder (``manami certs --robots``): the robot's services get ``robots/<robot>/``, the
    learner the first learner host's identity, the router ``router/`` and the fleet's access control.
    """
    base = Path(folder).expanduser().resolve()
    if (base / "robots").is_dir():
        robot_dir, hosts = base / "robots" / robot, sorted((base / "learners").glob("*/" + CERT_FILE))
        if not (robot_dir / CERT_FILE).is_file():
            known = ", ".join(sorted(p.name for p in (base / "robots").iterdir()))
            raise ValueError(f"--tls {folder}: no identity for robot {robot!r} in robots/ (there are: {known})")
        if not hosts:
            raise ValueError(f"--tls {folder}: no learner host identity in learners/")
        identities: dict[str, dict[str, Any]] = {
            name: {"bus.tls.dir": str(hosts[0].parent if name == "learner" else robot_dir)} for name in services
        }
        if "router" in identities:
            identities["router"] = {"bus.tls.dir": str(base / "router"),
                                    "router.access_control": str(base / "router" / "access-control.json5")}
        return identities
    if (base / "robot").is_dir() or (base / "pc").is_dir():
        robot_dir, learner = base / "robot", base / "pc"
    elif (base / CERT_FILE).is_file():
        robot_dir = learner = base
    else:
        raise ValueError(
            f"--tls {folder}: neither a `manami certs --out` folder (robot/, pc/, or robots/) nor an identity's"
            f" folder ({CERT_FILE})"
        )
    return {name: {"bus.tls.dir": str(learner if name == "learner" else robot_dir)} for name in services}


def run(args: argparse.Namespace) -> int:
    extra: dict[str, Any] = {
        "learner.algorithm": args.algorithm,
        "learner.steps": args.steps,
        "learner.duration": args.duration,
        "learner.data": args.data,
        "router.listen": [args.listen] if args.listen else None,
        "participant.paced": True if args.paced else None,
    }
    config = config_from_args(args, extra)
    services = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else list(config.up.services)
    if args.connect and "router" in services and not args.only:
        services.remove("router")
    router_listen = config.router.listen[0]
    connect = args.connect or connect_endpoint(router_listen)
    identities = tls_identities(args.tls, services, config.robot) if args.tls else {}
    if args.tls:
        require_tls_endpoints("router.listen (--listen)", [router_listen], because="--tls is given")
        require_tls_endpoints("--connect", [connect], because="--tls is given")
    overrides = overrides_from_args(args) | {k: v for k, v in extra.items() if v is not None}
    overrides["bus.connect"] = [connect]
    browser = args.body == "browser"
    if browser:
        services, body = browser_body(services, config.web.token or new_token())
        overrides = body | overrides  # --set wins over the body's choices
        token = overrides["web.token"]
    if "participant" in services and "participant" not in config.learner.wait_for:
        # the simulated sensors hear the person from it: the first step waits until it is up too
        overrides["learner.wait_for"] = [*config.learner.wait_for, "participant"]
    data = Path(config.learner.data)
    log_dir = data / "logs"
    # the steps are shown from the step log (StepView); the learner's other lines (an operator's
    # controls) pass through, its own step lines are dropped (forward_learner_lines)
    launcher = Launcher(
        services, args.config, overrides, router_listen, log_dir, learner_stdout=subprocess.PIPE,
        stop_timeout=config.up.stop_timeout, per_service=identities,
    )
    from rich.console import Console

    console = Console()
    step_log = SessionStore(data, config.learner.algorithm).log_path
    tail = StepTail(step_log)
    summary = SessionSummary(resumed_at=max((r.step for r in tail.read()), default=0))
    view = StepView(console, load_catalogue(config.catalogue).categories, summary)
    previous = signal.signal(signal.SIGTERM, _stop_on_sigterm)
    interrupted: str | None = None  # what stopped the run early: "Ctrl-C" or "SIGTERM"
    forwarder: threading.Thread | None = None
    try:
        launcher.start()
        if "learner" in launcher.processes:
            forwarder = forward_learner_lines(launcher.processes["learner"].popen.stdout, console)
        print(f"manami up: {', '.join(launcher.services)} for robot {config.robot} on {connect}; logs in {log_dir}",
              flush=True)
        if browser and "web" in launcher.services:
            host, port = parse_listen(str(overrides.get("web.listen", config.web.listen)))
            print(f"avatar: http://{host}:{port}/", flush=True)
            print(f"console: http://{host}:{port}/console?token={token}", flush=True)
            print("manami up: waiting for a browser: open the avatar address (it asks for the camera and the"
                  " microphone); the session begins when it connects", flush=True)
        reported: set[str] = set()
        # without a learner here, --duration is the launcher's own limit
        deadline = time.monotonic() + config.learner.duration if config.learner.duration else None
        while deadline is None or time.monotonic() < deadline or "learner" in launcher.services:
            for name, rc in launcher.exited().items():
                if name not in reported and (name != "learner" or rc != 0):
                    reported.add(name)
                    _report_exit(name, rc, log_dir)
            if "learner" in launcher.exited() or (
                "learner" not in launcher.services and len(launcher.exited()) == len(launcher.services)
            ):
                break
            launcher.wait(launcher.services[-1], timeout=0.2)
            view.show(tail.read())
        failed = {n: c for n, c in launcher.exited().items() if n != "learner" and c != 0}
    except KeyboardInterrupt as stopped:
        interrupted, failed = "SIGTERM" if isinstance(stopped, Terminated) else "Ctrl-C", {}
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            if forwarder is not None and "learner" in launcher.exited():
                forwarder.join(timeout=2.0)  # its last lines (why it stopped) before the pipe closes
            codes = launcher.stop()
        finally:
            view.show(tail.read())
            view.close()
    if "learner" in launcher.services:
        # Launcher.restarts comes with the launcher's restarts (issue 10); none before that
        restarts = getattr(launcher, "restarts", {})
        for line in summary.lines(data, step_log, restarts, interrupted):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        if codes.get("learner") not in (0, -signal.SIGTERM, 130, None):
            print(f"manami up: the learner exited with {codes.get('learner')}; see {log_dir / 'learner.log'}",
                  file=sys.stderr)
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGTERM, 130)}
    if bad:
        print(f"manami up: exit codes {bad}; see the logs in {log_dir}", file=sys.stderr)
    if interrupted:
        return 130
    return int(codes.get("learner", 0) or 0) or (1 if failed else 0)
