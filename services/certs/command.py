"""``manami certs``: a CA, the robot's certificate and the PC's (learner's) certificate, in one go.

Writes::

    OUT/ca/ca.pem, ca-key.pem           the CA; keep ca-key.pem off the robot and the PC
    OUT/robot/ca.pem, cert.pem, key.pem copy to the robot's /etc/manami/tls
    OUT/pc/ca.pem, cert.pem, key.pem    copy to the PC's /etc/manami/tls

Private keys are 0600, folders 0700. Existing files are never overwritten without ``--force``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from services.certs.authority import (
    DEFAULT_DAYS,
    LEARNER_COMMON_NAME,
    LOOPBACK_NAMES,
    ROBOT_COMMON_NAME,
    Authority,
)
from protocol.tls import CA_FILE, CERT_FILE, KEY_FILE

CA_KEY_FILE = "ca-key.pem"
DEFAULT_ROBOT_HOSTS = ("manami.local",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="folder to write ca/, robot/ and pc/ into")
    parser.add_argument(
        "--robot", action="append", metavar="HOST", default=None,
        help="a host name or IP address the PC uses to reach the robot; repeat for several"
        f" (default: {', '.join(DEFAULT_ROBOT_HOSTS)}; {', '.join(LOOPBACK_NAMES)} are always added)",
    )
    parser.add_argument(
        "--pc", action="append", metavar="HOST", default=None,
        help="a host name or IP address of the PC, for its certificate (default: none but the identity)",
    )
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity in days (default: {DEFAULT_DAYS})")
    parser.add_argument("--force", action="store_true", help="replace certificates and keys already in --out")


def run(args: argparse.Namespace) -> int:
    written = make_certificates(
        args.out, robot_hosts=args.robot or list(DEFAULT_ROBOT_HOSTS), pc_hosts=args.pc or [],
        days=args.days, force=args.force,
    )
    for path in written:
        print(f"{oct(path.stat().st_mode & 0o777)[2:]:>4}  {path}")
    print(
        f"robot identity {ROBOT_COMMON_NAME!r}: copy {args.out / 'robot'} to the robot's /etc/manami/tls;"
        f" learner identity {LEARNER_COMMON_NAME!r}: copy {args.out / 'pc'} to the PC's /etc/manami/tls;"
        f" keep {args.out / 'ca'} elsewhere"
    )
    return 0


def make_certificates(
    out: Path, *, robot_hosts: list[str], pc_hosts: list[str], days: int = DEFAULT_DAYS, force: bool = False
) -> list[Path]:
    """Make the CA and both identities under ``out``; returns the files written."""
    ca = Authority.create(days=days)
    robot = ca.issue(ROBOT_COMMON_NAME, [*robot_hosts, *LOOPBACK_NAMES], days=days)
    pc = ca.issue(LEARNER_COMMON_NAME, [*pc_hosts] or [LEARNER_COMMON_NAME], days=days)
    files: dict[Path, tuple[bytes, int]] = {
        out / "ca" / CA_FILE: (ca.certificate_pem, 0o644),
        out / "ca" / CA_KEY_FILE: (ca.key_pem, 0o600),
    }
    for folder, issued in (("robot", robot), ("pc", pc)):
        files[out / folder / CA_FILE] = (ca.certificate_pem, 0o644)
        files[out / folder / CERT_FILE] = (issued.certificate_pem, 0o644)
        files[out / folder / KEY_FILE] = (issued.key_pem, 0o600)

    existing = [path for path in files if path.exists() or path.is_symlink()]
    if existing and not force:
        raise FileExistsError(
            f"{len(existing)} certificate file(s) already exist, not replacing them (use --force to make"
            f" new ones; every node then needs the new files): {', '.join(str(p) for p in existing)}"
        )
    for path, (data, mode) in files.items():
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        _write_private(path, data, mode)
    return list(files)


def _write_private(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` with ``mode`` from the first byte (no window where a key is readable), atomically."""
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")  # mkstemp makes it 0600
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, mode)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
