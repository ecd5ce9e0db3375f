"""Reading an encrypted study's sealed files: the key store and study.json decoded once, not per file.

Method: a study of PARTICIPANTS participants (their keys in one store), FILES sealed files of about
10 kB spread over them, in a temporary folder. "Per file" is what ``read_bytes`` did before it kept
what it decoded: for each file, ``study_keys`` (study.json and the store read, decoded and checked)
and then unsealing. "Cached" is ``read_bytes`` now, from a cold cache: the store and study.json are
decoded at its first file and re-checked by ``stat`` (the store's mode 0600 too) at every file.
Both read the same files ROUNDS times, timed with perf_counter; the best round is printed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from bench.common import machine_line
from services.experiments import encryption

PARTICIPANTS, FILES, ROUNDS = 40, 200, 5


def make_study(root: Path) -> list[Path]:
    study, keys = root / "study", root / "keys.json"
    encryption.init_study(study, encrypt=True, keys=keys)
    encryption.use_keys(keys)
    store = encryption.study_keys(study)
    public = {f"P{i:02d}": store.new_key(f"P{i:02d}") for i in range(1, PARTICIPANTS + 1)}
    files = []
    for n in range(FILES):
        participant = f"P{n % PARTICIPANTS + 1:02d}"
        file = study / participant / f"steps-{n}.jsonl"
        file.parent.mkdir(exist_ok=True)
        file.write_bytes(b'{"step":1,"reward":0.5}\n' * 420)
        encryption.seal_file(file, public[participant], participant)
        files.append(file)
    return files


def per_file(file: Path) -> bytes:
    """``read_bytes`` as it was: the study's design and key store read again for every file."""
    data = file.read_bytes()
    store = encryption.study_keys(encryption.study_of(file))
    return encryption.unseal(store.private_key(encryption.sealed_for(data, file)), data, file)


def best_round(read, files: list[Path], cold) -> float:
    times = []
    for _ in range(ROUNDS):
        cold()
        started = time.perf_counter()
        for file in files:
            read(file)
        times.append(time.perf_counter() - started)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog="python -m bench.sealed_reads", description=__doc__.splitlines()[0]).parse_args(argv)
    print(machine_line("cryptography", "msgspec"))
    with tempfile.TemporaryDirectory() as folder:
        files = make_study(Path(folder))

        def cold() -> None:
            encryption._designs.clear()
            encryption._stores.clear()

        assert [per_file(f) for f in files] == [encryption.read_bytes(f) for f in files]
        before = best_round(per_file, files, cold)
        after = best_round(encryption.read_bytes, files, cold)
    print(f"{FILES} sealed files of {PARTICIPANTS} participants, best of {ROUNDS} rounds:")
    print(
        f"  per file (study.json and the store decoded each time): {before * 1e3:7.1f} ms ({before / FILES * 1e6:.0f} us a file)"
    )
    print(
        f"  cached (decoded once, stat-checked each time):         {after * 1e3:7.1f} ms ({after / FILES * 1e6:.0f} us a file)"
    )
    print(f"  {before / after:.2f} times as fast")
    encryption.use_keys(None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
