"""``manami up``: the robot as separate processes on loopback, a Zenoh router included.

By default every service runs with its simulated back-end and the simulated participant, the steps
are shown from the step log as they come (``services/up/view.py``: a line a step at a human pace, one
live status line when faster), and everything stops after ``--steps N`` (or ``--duration``, or
Ctrl-C) with a closing summary, leaving the step log, the learner state and each service's log in
``--data DIR``.
A service that dies is started again (``Launcher.supervise``: backoff, given up on after 5 deaths
in 60 s); the restarts are printed and written to ``<data>/session-summary.json``, with the back-end each
sensor ran (its detector and models, with their hashes, as its log named it). SIGINT or
SIGTERM stops the whole robot within a second with exit code 0, the learner's data saved.
``--only`` runs part of the robot: e.g. the sensors and actuators with the router on the robot,
``--only router,audio,range,vision,motion,voice,participant --listen tcp/0.0.0.0:7447``, and the
learner elsewhere, ``manami run learner --connect tcp/ROBOT:7447`` (or ``manami up --only learner
--connect ...``).

``--body browser``: the robot's body is a web page. The sensors and actuators run with their
browser back-ends, the web service serves the avatar page and the console, and there is no
simulated participant; the session begins when an avatar page connects. The two addresses are
printed on lines that begin ``avatar: `` and ``console: `` (each carries its own token).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from protocol.catalogue import load_catalogue
from protocol.keys import SENSOR_SERVICES
from protocol.steplog import StepTail, last_logged_step, step_log_path
from protocol.tls import CERT_FILE, SecurityConfigError, require_tls_endpoints
from services.common.consent import Scope, describe, scopes_argument, session_plan
from services.common.config import add_config_arguments
from services.config import Config, config_from_args, overrides_from_args
from services.common.private_files import write_private
from services.common.sensor_service import backend_said
from services.common.service import CANNOT_START, stop_on_signals
from services.learner.registry import ALGORITHM_NAMES, algorithm_help
from services.learner.folderlock import FolderInUse, FolderLock
from services.up.launcher import ORDER, Launcher, Outcome, cannot_start_line
from services.up.processes import connect_endpoint
from services.up.view import SessionSummary, StepView
from services.web.core import new_token, parse_listen


#: in ``--data``: how the session ended and what was restarted (``write_summary``)
SUMMARY_FILE = "session-summary.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument(
        "--algorithm",
        choices=list(ALGORITHM_NAMES),
        metavar="NAME",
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
        "--insecure",
        action="store_true",
        help="without --tls, let the router listen on a network over plain TCP (an isolated test network only:"
        " whoever reaches it can command the robot and read its camera)",
    )
    parser.add_argument(
        "--body",
        choices=BODIES,
        default="simulated",
        help="simulated (default): the simulated participant; browser: a web page is the robot's body (camera,"
        " microphone, arms, voice) and the console watches and steers the session (web.listen)",
    )
    parser.add_argument(
        "--tls",
        metavar="DIR",
        help="mutual TLS and the router's access control: DIR is what `manami certs --out DIR` made (robot/ for"
        " the router and the robot's services, pc/ for the learner) or one identity's folder, for every"
        " service started; the endpoints must then be tls/ (--listen tls/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--consent",
        type=scopes_argument,
        metavar="SCOPES",
        help="the participant's consent scopes (camera, audio, emotion, recording; `manami experiment run` passes"
        " theirs): what they did not consent to is not sensed (no vision without emotion or camera); no audio is"
        " refused. Not given: a session with nobody's consent on record, every sensor on",
    )


BODIES = ("simulated", "browser")
#: the services whose back-end is the avatar page with --body browser
BROWSER_SERVICES = ("audio", "range", "vision", "motion", "voice")


def browser_body(services: list[str], token: str, avatar_token: str) -> tuple[list[str], dict[str, Any]]:
    """The services and overrides of ``--body browser``: no participant, the web service (the
    console's ``token``, the avatar page's ``avatar_token``), browser back-ends, and a learner that
    begins when an avatar page connects."""
    chosen = [s for s in services if s != "participant"]
    if "web" not in chosen:
        chosen.append("web")
    overrides: dict[str, Any] = {f"{name}.backend": "browser" for name in BROWSER_SERVICES}
    overrides |= {"learner.begin_with": ["avatar"], "web.token": token, "web.avatar_token": avatar_token}
    return chosen, overrides


def consent_overrides(
    consent: tuple[Scope, ...], services: list[str], config: Config, browser: bool, overrides: dict[str, Any]
) -> tuple[list[str], dict[str, Any]]:
    """The services to start and the overrides for a participant's consent (``session_plan``): the
    services of sensors not sensed are left out, the learner does not ask or wait for them, and the
    avatar page's camera is off without camera consent. ConsentError for consent that runs nobody."""
    camera_gives_distance = browser or overrides.get("range.backend", config.range.backend) == "browser"
    plan = session_plan(consent, camera_gives_distance=camera_gives_distance)
    wait_for = overrides.get("learner.wait_for", config.learner.wait_for)
    print(f"manami up: consent {describe(consent)}: {plan.describe()}", flush=True)
    changes: dict[str, Any] = {
        "learner.not_sensed": list(plan.not_sensed),
        "learner.wait_for": [s for s in wait_for if s not in plan.left_out],
    }
    if not plan.camera:
        changes["web.camera"] = False
    return [s for s in services if s not in plan.left_out], changes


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


def follow(launcher: Launcher, tail: StepTail, view: StepView, console: Any, done: threading.Event) -> None:
    """Until ``done``: show the new steps of the log, and each (re)started learner's other lines."""
    forwarded: Any = None
    while not done.wait(0.2):
        learner = launcher.processes.get("learner")
        if learner is not None and learner.popen is not forwarded:
            forwarded = learner.popen
            forward_learner_lines(learner.popen.stdout, console)
        view.show(tail.read())


#: how the summary says the session ended (``Outcome.reason``)
ENDED = {
    "finished": "finished",
    "stopped": "stopped (Ctrl-C or SIGTERM)",
    "gave up": "stopped, a service given up on",
    "cannot start": "stopped, a service could not start",
}


PLAIN_TCP = (
    "manami up: plain TCP on loopback, for development: no certificates and no access control; a robot on a"
    " network runs with --tls (docs/security.md)"
)


def require_loopback(listen: str) -> None:
    """Without TLS the router ``manami up`` starts listens on loopback only: a plain-TCP endpoint open
    to the network would let anyone there command the robot and read its camera."""
    host = listen.partition("/")[2].rpartition(":")[0].strip("[]")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback:
        raise SecurityConfigError(
            f"router.listen (--listen): {listen!r} is open to the network over plain TCP, where anyone could command"
            " the robot; without --tls, manami up listens on loopback only (tcp/127.0.0.1:PORT); on a network,"
            " --tls DIR (docs/security.md)"
        )


def tls_identities(folder: str, services: list[str], robot: str = "") -> dict[str, dict[str, Any]]:
    """``bus.tls.dir`` for each service, from a ``manami certs --out`` folder: each of the robot's services
    and the router its own (``robot/<service>/``), the learner the PC's (``pc/``). The robot/ folder
    alone (``/etc/manami/tls`` on the robot) serves the robot's services.

    A fleet's folder (``manami certs --robots``): the robot's services get ``robots/<robot>/<service>/``,
    the learner the first learner host's identity, the router ``router/`` and the fleet's access control.
    """
    base = Path(folder).expanduser().resolve()
    identities: dict[str, dict[str, Any]] = {}
    if (base / "robots").is_dir():
        robot_dir, hosts = base / "robots" / robot, sorted((base / "learners").glob("*/" + CERT_FILE))
        if not robot_dir.is_dir():
            known = ", ".join(sorted(p.name for p in (base / "robots").iterdir()))
            raise ValueError(f"--tls {folder}: no identity for robot {robot!r} in robots/ (there are: {known})")
        if not hosts:
            raise ValueError(f"--tls {folder}: no learner host identity in learners/")
        learner, router = hosts[0].parent, base / "router"
        if "router" in services:
            identities["router"] = {"router.access_control": str(router / "access-control.json5")}
    elif (base / "robot").is_dir() or (base / "pc").is_dir():
        robot_dir, learner = base / "robot", base / "pc"
        router = robot_dir / "router"
    elif any((base / name / CERT_FILE).is_file() for name in ("router", *services)):
        robot_dir, learner, router = base, base / "learner", base / "router"  # the robot/ folder, as on the robot
    else:
        raise ValueError(
            f"--tls {folder}: not a `manami certs --out` folder (robot/ and pc/, or robots/) nor its robot/ folder"
        )
    for name in services:
        identity = learner if name == "learner" else router if name == "router" else robot_dir / name
        if not (identity / CERT_FILE).is_file():
            raise ValueError(
                f"--tls {folder}: no identity for the {name} ({identity / CERT_FILE} is missing; identities made"
                " before each service had its own are not enough: run manami certs again)"
            )
        identities[name] = {**identities.get(name, {}), "bus.tls.dir": str(identity)}
    return identities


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
    elif not config.bus.tls.enabled and "router" in services and not args.insecure:
        require_loopback(router_listen)
    overrides = overrides_from_args(args) | {k: v for k, v in extra.items() if v is not None}
    overrides["bus.connect"] = [connect]
    browser = args.body == "browser"
    if browser:
        web = config.web
        services, body = browser_body(services, web.token or new_token(), web.avatar_token or new_token())
        overrides = body | overrides  # --set wins over the body's choices
    if args.consent is not None:
        services, consented = consent_overrides(args.consent, services, config, browser, overrides)
        overrides |= consented
    wait_for = overrides.get("learner.wait_for", config.learner.wait_for)  # the consent's, if given
    if "participant" in services and "participant" not in wait_for:
        # the simulated sensors hear the person from it: the first step waits until it is up too
        overrides["learner.wait_for"] = [*wait_for, "participant"]
    data = Path(config.learner.data)
    # one session per data folder: taken before anything is written there (the services' logs, the
    # summary), and handed to the learner, which writes the step log
    folder_lock = FolderLock(data, "manami up") if "learner" in services else None
    if folder_lock is not None:
        try:
            folder_lock.acquire()
        except FolderInUse as exc:
            print(f"manami up: {exc}", file=sys.stderr, flush=True)
            return 1
        if folder_lock.took_over is not None:
            print(
                f"manami up: {data}: the session before ({folder_lock.took_over.describe()}) ended without letting"
                " the folder go; taking it over",
                file=sys.stderr,
                flush=True,
            )
    try:
        return run_session(args, config, services, overrides, router_listen, connect, identities, browser, folder_lock)
    finally:
        if folder_lock is not None:
            folder_lock.release()


def run_session(
    args: argparse.Namespace,
    config: Config,
    services: list[str],
    overrides: dict[str, Any],
    router_listen: str,
    connect: str,
    identities: dict[str, dict[str, Any]],
    browser: bool,
    folder_lock: FolderLock | None,
) -> int:
    """The session of ``run``, its data folder held (``folder_lock``) when it has a learner."""
    data = Path(config.learner.data)
    log_dir = data / "logs"
    token, avatar_token = overrides.get("web.token", ""), overrides.get("web.avatar_token", "")
    # the steps are shown from the step log (StepView); the learner's other lines (an operator's
    # controls) pass through, its own step lines are dropped (forward_learner_lines)
    launcher = Launcher(
        services,
        args.config,
        overrides,
        router_listen,
        log_dir,
        learner_stdout=subprocess.PIPE,
        stop_timeout=config.up.stop_timeout,
        per_service=identities,
        folder_lock=folder_lock,
    )
    log_path = step_log_path(config.learner.data, config.learner.algorithm)
    first_step = last_logged_step(log_path)
    outcome = Outcome("stopped")
    from rich.console import Console

    console = Console()
    tail = StepTail(log_path)
    summary = SessionSummary(resumed_at=max((r.step for r in tail.read()), default=0))
    view = StepView(console, load_catalogue(config.catalogue).categories, summary)
    done = threading.Event()
    watcher = threading.Thread(target=follow, args=(launcher, tail, view, console, done), name="steps", daemon=True)
    logs_before = log_sizes(log_dir, [name for name in services if name in SENSOR_SERVICES])
    with stop_on_signals() as stop:  # SIGINT and SIGTERM only set it: stopping is the code below
        started = time.monotonic()
        try:
            launcher.start(stop=stop)
            watcher.start()
            print(banner(launcher.services, config.robot, router_listen, connect, log_dir), flush=True)
            if not identities and not config.bus.tls.enabled:
                print(PLAIN_TCP, flush=True)
            if browser and "web" in launcher.services:
                host, port = parse_listen(str(overrides.get("web.listen", config.web.listen)))
                print(f"avatar: http://{host}:{port}/?token={avatar_token}", flush=True)
                print(f"console: http://{host}:{port}/console?token={token}", flush=True)
                print(
                    "manami up: waiting for a browser: open the avatar address (it asks for the camera and the"
                    " microphone); the session begins when it connects",
                    flush=True,
                )
            # without a learner here, --duration is the launcher's own limit
            until = started + config.learner.duration if config.learner.duration and "learner" not in services else None
            outcome = launcher.supervise(
                stop,
                until,
                restart_overrides=lambda name: learner_left(name, config, log_path, first_step, started),
                say=lambda line: print(line, file=sys.stderr, flush=True),
            )
        finally:
            if outcome.reason == "finished":
                time.sleep(0.3)  # the learner's last lines (why it stopped) through the pipe
            codes = launcher.stop()
            done.set()
            if watcher.is_alive():
                watcher.join(timeout=5.0)
            view.show(tail.read())
            view.close()
    if "learner" in launcher.services:
        for line in summary.lines(data, log_path, launcher.restarts, ENDED.get(outcome.reason, outcome.reason)):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
    summary_path = write_summary(data, launcher, outcome, codes, senses_said(log_dir, logs_before))
    for name, code in codes.items():  # the others that could not start either, while it was stopping
        if code == CANNOT_START and name != outcome.service:
            print(cannot_start_line(name, log_dir / f"{name}.log"), file=sys.stderr)
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGTERM, CANNOT_START)}
    if any(launcher.restarts.values()):
        print(
            f"manami up: restarts {dict((n, c) for n, c in launcher.restarts.items() if c)}; see {summary_path}",
            file=sys.stderr,
            flush=True,
        )
    if bad:
        print(f"manami up: exit codes {bad}; see the logs in {log_dir}", file=sys.stderr)
    # a stop that needed SIGKILL is no clean stop: whatever it was doing was cut, say so (one that ended only
    # while its stacks were being dumped, after the timeout, counts too: it was not done in time)
    killed = [name for name, code in codes.items() if code == -signal.SIGKILL or launcher.overran(name)]
    if killed:
        print(
            f"manami up: {', '.join(killed)} did not end within {config.up.stop_timeout:g} s of SIGTERM"
            " (up.stop_timeout): stacks in their logs, then killed (SIGKILL) if still running",
            file=sys.stderr,
        )
    return 1 if outcome.reason in ("gave up", "cannot start") or killed else 0


def banner(services: list[str], robot: str, router_listen: str, connect: str, log_dir: Path) -> str:
    """The first line: what runs, and where the router is (where it listens, when it runs here: a
    listen on 0.0.0.0 is open to the network, which dialling it on 127.0.0.1 would not show)."""
    where = f"the router listening on {router_listen}" if "router" in services else f"the router at {connect}"
    return f"manami up: {', '.join(services)} for robot {robot}, {where}; logs in {log_dir}"


def learner_left(name: str, config: Config, log_path: Path, first_step: int, started: float) -> dict[str, Any] | None:
    """The overrides for a restart of ``name``: for the learner, the steps and the time still left
    of this session (it resumes from its checkpoint); ``None`` when nothing is left."""
    if name != "learner":
        return {}
    left: dict[str, Any] = {}
    if config.learner.steps:
        steps = config.learner.steps - (last_logged_step(log_path) - first_step)
        if steps <= 0:
            return None
        left["learner.steps"] = steps
    if config.learner.duration:
        seconds = config.learner.duration - (time.monotonic() - started)
        if seconds <= 0:
            return None
        left["learner.duration"] = seconds
    return left


def log_sizes(log_dir: Path, services: list[str]) -> dict[str, int]:
    """How long each service's log is before a session (a log is appended to, session after session)."""
    return {
        name: (log_dir / f"{name}.log").stat().st_size if (log_dir / f"{name}.log").exists() else 0 for name in services
    }


def senses_said(log_dir: Path, since: dict[str, int]) -> dict[str, str]:
    """Each sensor service's back-end (its device, model, detector and the models' hashes) as its log named
    it in this session, from ``since`` (``log_sizes`` when it began); a service that named none is left out."""
    said = {}
    for name in SENSOR_SERVICES:
        path = log_dir / f"{name}.log"
        if name not in since or not path.exists():
            continue
        with path.open("rb") as log:
            log.seek(since[name])
            backend = backend_said(name, log.read().decode(errors="replace"))
        if backend is not None:
            said[name] = backend
    return said


def write_summary(
    data: Path, launcher: Launcher, outcome: Outcome, codes: dict[str, int], senses: dict[str, str] | None = None
) -> Path:
    """``<data>/session-summary.json``: how the session ended, each service's restarts and exit code, and
    the back-end each sensor ran (``senses``: which detectors and models, with their hashes)."""
    path = data / SUMMARY_FILE
    summary = {
        "outcome": outcome.reason,
        "service": outcome.service,
        "restarts": launcher.restarts,
        "exit_codes": codes,
        "senses": senses or {},
    }
    return write_private(path, json.dumps(summary, indent=2) + "\n")
