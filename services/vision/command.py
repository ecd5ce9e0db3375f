"""``manami vision``: get DeepFace's emotion weights, and see which emotion model the robot will use."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import urllib.request
from pathlib import Path

from services.common.model_files import ModelFile, ModelMissing, file_sha256
from services.vision.backends import deepface_model
from services.vision.backends.deepface_model import WEIGHTS_FILE, weights_path

DOWNLOAD_TIMEOUT = 60.0  # seconds without a byte before a source is given up
MAX_WEIGHTS_BYTES = 64 << 20  # the file is 5.9 MB; a source sending more is not sending it
CHUNK = 1 << 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="vision_action", required=True, metavar="ACTION")
    fetch = actions.add_parser(
        "fetch-weights",
        help=f"download DeepFace's {WEIGHTS_FILE} (on a machine that is online) and check its SHA-256",
        description=f"Download DeepFace's {WEIGHTS_FILE} into HOME/.deepface/weights/, check it is the pinned "
        "file (SHA-256) and that it loads. Copy that file to the same place on the robot if the robot is offline.",
    )
    fetch.add_argument("--home", help="DeepFace home (default: $DEEPFACE_HOME or your home folder)")
    fetch.add_argument(
        "--url",
        action="append",
        help="where to download it from, tried in order (a mirror, or file:///path on a USB stick); "
        "default: DeepFace's release, then its Hugging Face copy",
    )
    check = actions.add_parser("check", help='say which emotion model `model = "auto"` picks, and why')
    check.add_argument("--home", help="DeepFace home (default: $DEEPFACE_HOME or your home folder)")


def _download(url: str, to: Path) -> None:
    """``url`` (http, https or file) into ``to``, refusing one larger than the weights can be."""
    size = 0
    with urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT) as source, to.open("wb") as out:
        while chunk := source.read(CHUNK):
            size += len(chunk)
            if size > MAX_WEIGHTS_BYTES:
                raise ValueError(f"it sends more than {MAX_WEIGHTS_BYTES >> 20} MB")
            out.write(chunk)


def _default_urls() -> list[str]:
    from deepface.models.demography.onnx.Emotion import WEIGHTS_URL

    return [WEIGHTS_URL] if isinstance(WEIGHTS_URL, str) else list(WEIGHTS_URL)


def fetch_weights(home: str | None, urls: list[str] | None = None, pin: ModelFile = deepface_model.WEIGHTS) -> int:
    target = weights_path(home)
    if target.is_file():
        try:
            pin.verified(target)
        except ModelMissing as altered:
            print(altered, file=sys.stderr)
            return 1
        print(f"vision: {target} is there already and is the pinned file ({target.stat().st_size} bytes)")
        return 0
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".part")  # never at the model's path until its hash is right
    failures = []
    pinned = pin.sha256
    for url in urls or _default_urls():
        try:
            _download(url, partial)
            found = file_sha256(partial)
            if found != pinned:
                raise ValueError(
                    f"it sent a file that is not the pinned one (SHA-256 {found[:16]}..., expected {pinned[:16]}...)"
                )
        except (OSError, ValueError) as exc:
            failures.append(f"{url}: {exc}")
            with contextlib.suppress(FileNotFoundError):
                partial.unlink()
            continue
        os.replace(partial, target)
        break
    else:
        for failure in failures:
            print(f"vision: the download failed: {failure}", file=sys.stderr)
        print(f"vision: copy {WEIGHTS_FILE} from a machine that has it to {target}", file=sys.stderr)
        return 1
    import onnxruntime

    session = onnxruntime.InferenceSession(str(target), providers=["CPUExecutionProvider"])
    shape = session.get_inputs()[0].shape
    print(
        f"vision: {target} is ready ({pin.describe()}, input {shape}); copy it to the same place on the robot if needed"
    )
    return 0


def check(home: str | None, pin: ModelFile = deepface_model.WEIGHTS) -> int:
    from services.vision.backends.models import choose_model

    model, reason = choose_model("auto", deepface_home=home, deepface_pin=pin)
    print(f'vision: model "auto" uses the {model.describe()}\nvision: {reason}')
    return 0


def run(args: argparse.Namespace) -> int:
    if args.vision_action == "fetch-weights":
        return fetch_weights(args.home, args.url)
    return check(args.home)
