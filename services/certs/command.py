"""``manami certs``: a CA, one certificate per service of the robot and the PC's (learner's), in one go.

Writes::

    OUT/ca/ca.pem, ca-key.pem                   the CA; keep ca-key.pem off the robot and the PC
    OUT/robot/router/ca.pem, cert.pem, key.pem  the router (CN manami-router, naming the robot's hosts)
    OUT/robot/<service>/...                     each of the robot's services: CN <service>.<robot id>
    OUT/robot/learner/...                       a learner on the robot itself: CN manami-learner
    OUT/pc/ca.pem, cert.pem, key.pem            the PC (CN manami-learner): copy to its /etc/manami/tls

Copy ``OUT/robot`` to the robot's /etc/manami/tls: each service takes /etc/manami/tls/<service>. The
router makes its access control from the service table (services/certs/acl.py): each identity may
send and hear only what its service's row says.

For a fleet, ``--robots r1,r2`` (and ``--learners HOST,...``, default ``manami-learner``) writes one
identity per service of each robot and per learner host instead, and the router's access control
made from them::

    OUT/robots/<robot>/<service>/...    CN <service>.<robot>: that service's row, under manami/<robot>/ only
    OUT/learners/<host>/...             CN = the host's name: the learner's and the tools' rows, any robot
    OUT/router/...                      CN manami-router: the fleet's router(s)
    OUT/router/access-control.json5     router.access_control for the router(s)

Private keys are 0600, folders 0700. Existing files are never overwritten without ``--force``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from typing import TYPE_CHECKING

from services.config import Config
from services.certs.acl import ROBOT_IDENTITIES, check_names, router_config_text
from services.common.private_files import private_folder, write_private
from services.common.identities import (
    DEFAULT_DAYS,
    LEARNER_COMMON_NAME,
    LEARNER_ROLE,
    LOOPBACK_NAMES,
    ROBOT_ROLE,
    ROUTER_COMMON_NAME,
    ROUTER_ROLE,
    service_common_name,
)
from protocol.tls import CA_FILE, CERT_FILE, KEY_FILE

if TYPE_CHECKING:
    from services.certs.authority import Authority, Issued

CA_KEY_FILE = "ca-key.pem"
ACCESS_CONTROL_FILE = "access-control.json5"
DEFAULT_ROBOT_HOSTS = ("manami.local",)
DEFAULT_ROBOT_ID = Config().robot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="folder to write ca/, robot/ and pc/ into")
    parser.add_argument(
        "--robot",
        action="append",
        metavar="HOST",
        default=None,
        help="a host name or IP address the PC uses to reach the robot; repeat for several"
        f" (default: {', '.join(DEFAULT_ROBOT_HOSTS)}; {', '.join(LOOPBACK_NAMES)} are always added)",
    )
    parser.add_argument(
        "--pc",
        action="append",
        metavar="HOST",
        default=None,
        help="a host name or IP address of the PC, for its certificate (default: none but the identity)",
    )
    parser.add_argument(
        "--robot-id",
        default=DEFAULT_ROBOT_ID,
        help=f"the robot's id (config `robot`), in its services' certificates (default: {DEFAULT_ROBOT_ID})",
    )
    parser.add_argument(
        "--robots",
        metavar="NAMES",
        type=_names,
        help="a fleet: one identity per robot id (comma-separated), in robots/<name>/, and the router's ACL made"
        " from them in router/; --robot then names the hosts the robots' router is reached at",
    )
    parser.add_argument(
        "--learners",
        metavar="NAMES",
        type=_names,
        help=f"with --robots: the learner hosts, one identity each, in learners/<name>/ (default {LEARNER_COMMON_NAME})",
    )
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity in days (default: {DEFAULT_DAYS})")
    parser.add_argument("--force", action="store_true", help="replace certificates and keys already in --out")


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def run(args: argparse.Namespace) -> int:
    if args.learners and not args.robots:
        raise ValueError("--learners: only with --robots (a fleet)")
    if args.robots is not None:
        learners = args.learners or [LEARNER_COMMON_NAME]
        written = make_fleet_certificates(
            args.out,
            robots=args.robots,
            learners=learners,
            router_hosts=args.robot or list(DEFAULT_ROBOT_HOSTS),
            pc_hosts=args.pc or [],
            days=args.days,
            force=args.force,
        )
        for path in written:
            print(f"{oct(path.stat().st_mode & 0o777)[2:]:>4}  {path}")
        print(
            f"robots {', '.join(args.robots)}: copy {args.out / 'robots'}/<robot> to each robot's /etc/manami/tls;"
            f" learner hosts {', '.join(learners)}: {args.out / 'learners'}/<host>; the router: {args.out / 'router'}"
            f" with router.access_control = {args.out / 'router' / ACCESS_CONTROL_FILE}; keep {args.out / 'ca'} elsewhere"
        )
        return 0
    written = make_certificates(
        args.out,
        robot=args.robot_id,
        robot_hosts=args.robot or list(DEFAULT_ROBOT_HOSTS),
        pc_hosts=args.pc or [],
        days=args.days,
        force=args.force,
    )
    for path in written:
        print(f"{oct(path.stat().st_mode & 0o777)[2:]:>4}  {path}")
    print(
        f"robot {args.robot_id!r}, one identity per service: copy {args.out / 'robot'} to the robot's"
        " /etc/manami/tls (each service takes its own folder there);"
        f" learner identity {LEARNER_COMMON_NAME!r}: copy {args.out / 'pc'} to the PC's /etc/manami/tls;"
        f" keep {args.out / 'ca'} elsewhere"
    )
    return 0


def make_certificates(
    out: Path,
    *,
    robot: str = DEFAULT_ROBOT_ID,
    robot_hosts: list[str],
    pc_hosts: list[str],
    days: int = DEFAULT_DAYS,
    force: bool = False,
) -> list[Path]:
    """Make the CA, the router's, each robot service's and the PC's identities under ``out``; returns
    the files written."""
    check_names([robot], [LEARNER_COMMON_NAME])
    from services.certs.authority import Authority  # the security extra's cryptography

    ca = Authority.create(days=days)
    identities: dict[Path, Issued] = {
        out / "robot" / "router": ca.issue(
            ROUTER_COMMON_NAME, [*robot_hosts, *LOOPBACK_NAMES], days=days, role=ROUTER_ROLE
        ),
        **_service_identities(ca, out / "robot", robot, days),
        # a learner on the robot itself (deploy/robot.toml's default): the learner host's identity
        out / "robot" / "learner": ca.issue(LEARNER_COMMON_NAME, [LEARNER_COMMON_NAME], days=days, role=LEARNER_ROLE),
        out / "pc": ca.issue(LEARNER_COMMON_NAME, [*pc_hosts] or [LEARNER_COMMON_NAME], days=days, role=LEARNER_ROLE),
    }
    return _write_all(_files(out, ca, identities), force)


def _service_identities(ca: Authority, folder: Path, robot: str, days: int) -> dict[Path, Issued]:
    """``folder/<service>``: an identity for each of the robot's services (its CN names both)."""
    return {
        folder / spec.name: ca.issue(
            service_common_name(spec.name, robot), [service_common_name(spec.name, robot)], days=days, role=ROBOT_ROLE
        )
        for spec in ROBOT_IDENTITIES
    }


def _files(out: Path, ca: Authority, identities: dict[Path, Issued]) -> dict[Path, tuple[bytes, int]]:
    files: dict[Path, tuple[bytes, int]] = {
        out / "ca" / CA_FILE: (ca.certificate_pem, 0o644),
        out / "ca" / CA_KEY_FILE: (ca.key_pem, 0o600),
    }
    for folder, issued in identities.items():
        files[folder / CA_FILE] = (ca.certificate_pem, 0o644)
        files[folder / CERT_FILE] = (issued.certificate_pem, 0o644)
        files[folder / KEY_FILE] = (issued.key_pem, 0o600)
    return files


def make_fleet_certificates(
    out: Path,
    *,
    robots: list[str],
    learners: list[str],
    router_hosts: list[str],
    pc_hosts: list[str],
    days: int = DEFAULT_DAYS,
    force: bool = False,
) -> list[Path]:
    """The CA, one identity per robot and learner host, the router's, and the router's ACL file."""
    check_names(robots, learners)
    from services.certs.authority import Authority  # the security extra's cryptography

    ca = Authority.create(days=days)
    identities: dict[Path, Issued] = {}
    for robot in robots:
        identities |= _service_identities(ca, out / "robots" / robot, robot, days)
    for host in learners:
        identities[out / "learners" / host] = ca.issue(host, [*pc_hosts] or [host], days=days, role=LEARNER_ROLE)
    identities[out / "router"] = ca.issue(
        ROUTER_COMMON_NAME, [*router_hosts, *LOOPBACK_NAMES], days=days, role=ROUTER_ROLE
    )
    files = _files(out, ca, identities)
    files[out / "router" / ACCESS_CONTROL_FILE] = (router_config_text(robots, learners).encode(), 0o644)
    return _write_all(files, force)


def _write_all(files: dict[Path, tuple[bytes, int]], force: bool) -> list[Path]:
    existing = [path for path in files if path.exists() or path.is_symlink()]
    if existing and not force:
        raise FileExistsError(
            f"{len(existing)} certificate file(s) already exist, not replacing them (use --force to make"
            f" new ones; every node then needs the new files): {', '.join(str(p) for p in existing)}"
        )
    for path, (data, mode) in files.items():
        # its mode from the first byte (no window where a key is readable), atomically, its folders 0700
        private_folder(path.parent)
        write_private(path, data, durable=True, sync_directory=False, mode=mode)
    return list(files)
