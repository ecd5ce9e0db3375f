"""Encryption at rest of a study, opt in (``manami experiment init --encrypt``), one key per participant.

The study's design (``<study>/study.json``, ``StudyDesign``) says whether it is encrypted. Each
participant of an encrypted study gets their own X25519 key pair when added (``manami participants
add``): the public half goes in their participant.json, the private half in the experimenter's key
store (``KeyStore``: one JSON file, 0600, outside the study folder, named by ``--keys`` or
``MANAMI_STUDY_KEYS``; a path, never a key, on the command line).

A file is sealed (``seal``) for its participant: a fresh X25519 key agreement with their public key,
HKDF-SHA256 to an AES-256-GCM key, the file's header (``manami-sealed 1 <id>``) authenticated with
it. Writing needs only the public key, so the robot that runs sessions and records answers holds no
key that reads them; reading (``read_bytes``) needs the private key from the store. Destroying a
participant's private key (``manami erase``) makes every copy of their sealed files unreadable,
backups included (crypto-shredding).

What is sealed, and when (docs/encryption.md): a part's folder, every file in it, the moment the part
is done (``seal_folder``), and a folder set aside by ``--redo``; a participant's answers
(``<study>/<id>/answers.csv``). A part under way or interrupted stays as the learner writes it, in
the clear, until it is done (a failed one until ``--redo`` sets it aside): the learner resumes from it. participant.json and session.json stay in
the clear (order, seeds, consent, times: what the robot needs to run and enforce consent).

Readers find the key store once per process: ``use_keys(path)`` (a command's ``--keys``), else
the environment's ``MANAMI_STUDY_KEYS``. ``read_bytes`` decodes the store and study.json once, and
again only when their files change (their ``stat``), checking the store's mode at every file; a
store this process saves (``KeyStore.destroy``: ``manami erase``) is forgotten before it is written.
"""

from __future__ import annotations

import argparse
import base64
import os
import secrets
import stat
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import msgspec

from services.common.private_files import private_folder, write_private

DESIGN_FILE = "study.json"
KEYS_ENV = "MANAMI_STUDY_KEYS"
CIPHER = "X25519-HKDF-SHA256-AES-256-GCM"
#: a sealed file starts with this, then the participant's id and a newline (the header, authenticated)
MAGIC = b"manami-sealed 1 "
_EPHEMERAL = 32
_NONCE = 12
_STORE_FORMAT = "manami-study-keys 1"


class EncryptionError(ValueError):
    """A sealed file that cannot be read or written; the message names the file or the key."""


class StudyDesign(msgspec.Struct, frozen=True, kw_only=True):
    """``<study>/study.json``: how the study was set up (``init_study``)."""

    created: float
    encrypted: bool = False
    #: what seals the participants' files (``CIPHER``); empty when not encrypted
    cipher: str = ""
    #: a random id the key store repeats, so a store is never used with another study's folder
    study_id: str = ""


class StoreFile(msgspec.Struct, kw_only=True):
    format: str
    study_id: str
    #: participant -> their X25519 private key, base64
    keys: dict[str, str] = {}


# --- the study's design -------------------------------------------------------------------------


def load_design(study: str | os.PathLike[str]) -> StudyDesign | None:
    """The study's ``study.json`` (None: a study made before it, or without ``init``: not encrypted)."""
    file = Path(study) / DESIGN_FILE
    if not file.exists():
        return None
    try:
        return msgspec.json.decode(file.read_bytes(), type=StudyDesign)
    except msgspec.DecodeError as exc:
        raise EncryptionError(f"{file}: not a study design ({exc})") from None


def is_encrypted(study: str | os.PathLike[str]) -> bool:
    design = load_design(study)
    return design is not None and design.encrypted


def init_study(study: str | os.PathLike[str], encrypt: bool, keys: str | os.PathLike[str] | None) -> StudyDesign:
    """Make a study folder and its ``study.json``; with ``encrypt``, its empty key store at ``keys``
    (or ``MANAMI_STUDY_KEYS``), which must not exist yet. A folder that holds a design or a
    participant already is refused: their files were written in the clear."""
    folder = Path(study)
    if (folder / DESIGN_FILE).exists():
        raise EncryptionError(f"{folder / DESIGN_FILE} exists already: the study was set up before")
    if folder.is_dir() and any(child.is_dir() for child in folder.iterdir()):
        raise EncryptionError(f"{folder} holds participants already; set up a new study in an empty folder")
    design = StudyDesign(created=time.time())
    if encrypt:
        store_path = keys_path(keys, folder)
        if store_path.exists():
            raise EncryptionError(f"key store {store_path} exists already; name a new file (--keys)")
        design = StudyDesign(created=design.created, encrypted=True, cipher=CIPHER, study_id=secrets.token_hex(16))
        KeyStore(store_path, StoreFile(format=_STORE_FORMAT, study_id=design.study_id)).save()
    private_folder(folder)
    data = msgspec.json.format(msgspec.json.encode(design), indent=2) + b"\n"
    write_private(folder / DESIGN_FILE, data, durable=True)
    return design


# --- the key store ------------------------------------------------------------------------------


def keys_path(given: str | os.PathLike[str] | None, study: str | os.PathLike[str]) -> Path:
    """The key store's path: ``given`` (``--keys``), else ``MANAMI_STUDY_KEYS``; one inside the study
    folder is refused (the keys would travel, and be erased, with the data they protect)."""
    named = given if given is not None else os.environ.get(KEYS_ENV) or None
    if named is None:
        raise EncryptionError(f"{study} is an encrypted study: name its key store with --keys FILE or {KEYS_ENV}")
    path = Path(named)
    if path.resolve().is_relative_to(Path(study).resolve()):
        raise EncryptionError(f"key store {path} is inside the study folder {study}; keep it outside")
    return path


class KeyStore:
    """The experimenter's private keys of one study's participants (``StoreFile``), a 0600 file."""

    def __init__(self, path: Path, content: StoreFile) -> None:
        self.path = path
        self.content = content

    @classmethod
    def load(cls, path: Path, design: StudyDesign) -> KeyStore:
        cls.checked_stat(path)
        return cls.read(path, design)

    @staticmethod
    def checked_stat(path: Path) -> os.stat_result:
        """The store file's stat; EncryptionError when it is missing or others can read it."""
        try:
            info = path.stat()
        except FileNotFoundError:
            raise EncryptionError(f"key store {path}: no such file") from None
        if stat.S_IMODE(info.st_mode) & 0o077:
            raise EncryptionError(
                f"key store {path} can be read by others (mode {stat.S_IMODE(info.st_mode):04o}); chmod 600 it"
            )
        return info

    @classmethod
    def read(cls, path: Path, design: StudyDesign) -> KeyStore:
        """The store at ``path`` (its mode checked by the caller), checked to be ``design``'s."""
        try:
            content = msgspec.json.decode(path.read_bytes(), type=StoreFile)
        except msgspec.DecodeError as exc:
            raise EncryptionError(f"key store {path}: not a key store ({exc})") from None
        if content.format != _STORE_FORMAT:
            raise EncryptionError(f"key store {path}: format {content.format!r}, not {_STORE_FORMAT!r}")
        if content.study_id != design.study_id:
            raise EncryptionError(f"key store {path} holds another study's keys")
        return cls(path, content)

    def save(self) -> None:
        data = msgspec.json.format(msgspec.json.encode(self.content), indent=2) + b"\n"
        # before the write: a key destroyed here is never read from the cache again, even if the write fails
        _forget(self.path)
        write_private(self.path, data, durable=True)

    def new_key(self, participant: str) -> str:
        """A new key pair for ``participant``: the private key saved in the store (before anything
        is sealed with it), the public key returned, base64."""
        from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey

        if participant in self.content.keys:
            raise EncryptionError(f"key store {self.path} has a key for {participant} already")
        private = X25519PrivateKey.generate()
        self.content.keys[participant] = _b64(private.private_bytes_raw())
        self.save()
        return _b64(private.public_key().public_bytes_raw())

    def private_key(self, participant: str) -> bytes:
        try:
            return base64.b64decode(self.content.keys[participant], validate=True)
        except KeyError:
            raise EncryptionError(
                f"key store {self.path} has no key for {participant} (erased, or another store)"
            ) from None

    def destroy(self, participant: str) -> bool:
        """Remove ``participant``'s key, durably; True when there was one."""
        if self.content.keys.pop(participant, None) is None:
            return False
        self.save()
        return True


def _b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode("ascii")


_chosen: Path | None = None


def use_keys(path: str | os.PathLike[str] | None) -> None:
    """The key store this process reads sealed files with (a command's ``--keys``; None: the environment's)."""
    global _chosen
    _chosen = None if path is None else Path(path)


def study_keys(study: str | os.PathLike[str]) -> KeyStore:
    """The key store of ``study`` (``use_keys`` or ``MANAMI_STUDY_KEYS``), checked; EncryptionError in one
    line when none is named, it is missing, too open, or another study's."""
    return KeyStore.load(keys_path(_chosen, study), _encrypted(study, load_design(study)))


def _encrypted(study: str | os.PathLike[str], design: StudyDesign | None) -> StudyDesign:
    if design is None or not design.encrypted:
        raise EncryptionError(f"{study} is not an encrypted study (no {DESIGN_FILE} saying so)")
    return design


# --- sealing ------------------------------------------------------------------------------------


def _header(participant: str) -> bytes:
    return MAGIC + participant.encode("ascii") + b"\n"


def _aes_key(shared: bytes, ephemeral: bytes, recipient: bytes) -> bytes:
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    return HKDF(algorithm=hashes.SHA256(), length=32, salt=ephemeral + recipient, info=MAGIC.strip()).derive(shared)


def seal(public_key: str, participant: str, data: bytes) -> bytes:
    """``data`` sealed for ``participant`` (their public key, base64)."""
    from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    recipient = base64.b64decode(public_key, validate=True)
    ephemeral = X25519PrivateKey.generate()
    ephemeral_public = ephemeral.public_key().public_bytes_raw()
    key = _aes_key(ephemeral.exchange(X25519PublicKey.from_public_bytes(recipient)), ephemeral_public, recipient)
    nonce = os.urandom(_NONCE)
    header = _header(participant)
    return header + ephemeral_public + nonce + AESGCM(key).encrypt(nonce, data, header)


def is_sealed(data: bytes) -> bool:
    return data.startswith(MAGIC)


def sealed_for(data: bytes, where: str | os.PathLike[str]) -> str:
    """The participant a sealed file is sealed for (its header)."""
    end = data.find(b"\n")
    if not is_sealed(data) or end < 0:
        raise EncryptionError(f"{where}: not a sealed file")
    return data[len(MAGIC) : end].decode("ascii", "replace")


def unseal(private_key: bytes, data: bytes, where: str | os.PathLike[str]) -> bytes:
    """The content of sealed ``data``; EncryptionError naming ``where`` when it does not authenticate."""
    from cryptography.exceptions import InvalidTag
    from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM

    participant = sealed_for(data, where)
    body = data[len(_header(participant)) :]
    ephemeral_public, nonce, ciphertext = (
        body[:_EPHEMERAL],
        body[_EPHEMERAL : _EPHEMERAL + _NONCE],
        body[_EPHEMERAL + _NONCE :],
    )
    private = X25519PrivateKey.from_private_bytes(private_key)
    recipient = private.public_key().public_bytes_raw()
    try:
        shared = private.exchange(X25519PublicKey.from_public_bytes(ephemeral_public))
        return AESGCM(_aes_key(shared, ephemeral_public, recipient)).decrypt(nonce, ciphertext, _header(participant))
    except (InvalidTag, ValueError):
        raise EncryptionError(
            f"{where}: does not authenticate with {participant}'s key (changed since it was sealed, or another key)"
        ) from None


def study_of(path: Path) -> Path:
    """The study folder a participant's file is in: the nearest folder above it with a ``study.json``."""
    for folder in path.resolve().parents:
        if (folder / DESIGN_FILE).exists():
            return folder
    raise EncryptionError(f"{path}: sealed, and in no study folder (no {DESIGN_FILE} above it)")


# --- reading: the design and the key store read once, while their files stay as they were ----------

#: what a file's stat says of its content: a rewrite in place changes its ctime (which no one can set
#: back), a replacement (write_private) its inode, so an equal identity means the same bytes
_Identity = tuple[int, int, int, int, int]
_designs: dict[Path, tuple[_Identity, StudyDesign | None]] = {}
#: by the store's path and the study it was checked against (``KeyStore.read``)
_stores: dict[tuple[Path, str], tuple[_Identity, KeyStore]] = {}
_Key = TypeVar("_Key")
_Value = TypeVar("_Value")


def _identity(info: os.stat_result) -> _Identity:
    return (info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns, info.st_ctime_ns)


def _cached(
    cache: dict[_Key, tuple[_Identity, _Value]], key: _Key, identity: _Identity, read: Callable[[], _Value]
) -> _Value:
    """``read()``, or what it returned last for ``key`` while its file's ``identity`` stayed the same."""
    hit = cache.get(key)
    if hit is not None and hit[0] == identity:
        return hit[1]
    value = cache[key] = (identity, read())
    return value[1]


def _forget(store: Path) -> None:
    for key in [key for key in _stores if key[0] == store]:
        del _stores[key]


def _reading_keys(study: Path) -> KeyStore:
    """``study_keys(study)`` for reading, its files decoded again only when they changed; the store's
    mode is checked at every call, as ``study_keys`` does."""
    file = study / DESIGN_FILE
    try:
        design_identity = _identity(file.stat())
    except FileNotFoundError:
        design = load_design(study)
    else:
        design = _cached(_designs, file, design_identity, lambda: load_design(study))
    checked = _encrypted(study, design)
    path = keys_path(_chosen, study)
    identity = _identity(KeyStore.checked_stat(path))
    return _cached(_stores, (path, checked.study_id), identity, lambda: KeyStore.read(path, checked))


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """A study file's content: as it is, or unsealed with its participant's key from the study's key store."""
    file = Path(path)
    data = file.read_bytes()
    if not is_sealed(data):
        return data
    return unseal(_reading_keys(study_of(file)).private_key(sealed_for(data, file)), data, file)


def seal_file(path: Path, public_key: str, participant: str) -> bool:
    """Seal ``path`` in place, atomically (the clear file stays whole until the sealed one replaces it);
    False when it was sealed already."""
    data = path.read_bytes()
    if is_sealed(data):
        return False
    before = path.stat()
    write_private(path, seal(public_key, participant, data), durable=True, sync_directory=False)
    # its times kept: erasure reads when a killed run ended from its files' (erasure.close_runs)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    return True


def seal_folder(folder: Path, public_key: str, participant: str, skip: frozenset[str] = frozenset()) -> int:
    """Seal every regular file under ``folder`` not sealed yet (names in ``skip`` left: lock files);
    how many were sealed. Each file is replaced atomically, so a crash midway leaves each file whole,
    sealed or not, and sealing again finishes the rest."""
    sealed = 0
    for file in sorted(folder.rglob("*")):
        if file.is_file() and not file.is_symlink() and file.name not in skip:
            sealed += seal_file(file, public_key, participant)
    return sealed


def add_keys_argument(parser: argparse.ArgumentParser) -> None:
    """``--keys FILE``: an encrypted study's key store, for the commands that read or add to one."""
    parser.add_argument(
        "--keys",
        metavar="FILE",
        help=f"an encrypted study's key store: a 0600 file outside the study folder (default: ${KEYS_ENV})",
    )
