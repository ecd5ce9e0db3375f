"""``manami vision``: get DeepFace's emotion weights, and see which emotion model the robot will use."""

from __future__ import annotations

import argparse
import os
import sys

from services.vision.backends.deepface_model import WEIGHTS_FILE, resolve_deepface_home, weights_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="vision_action", required=True, metavar="ACTION")
    fetch = actions.add_parser(
        "fetch-weights",
        help=f"download DeepFace's {WEIGHTS_FILE} (on a machine that is online)",
        description=f"Download DeepFace's {WEIGHTS_FILE} into HOME/.deepface/weights/ and check that it "
        "loads. Copy that file to the same place on the robot if the robot is offline.",
    )
    fetch.add_argument("--home", help="DeepFace home (default: $DEEPFACE_HOME or your home folder)")
    check = actions.add_parser("check", help='say which emotion model `model = "auto"` picks, and why')
    check.add_argument("--home", help="DeepFace home (default: $DEEPFACE_HOME or your home folder)")


def fetch_weights(home: str | None) -> int:
    target = weights_path(home)
    if target.is_file():
        print(f"vision: {target} is there already ({target.stat().st_size} bytes)")
        return 0
    os.environ["DEEPFACE_HOME"] = str(resolve_deepface_home(home))
    os.environ.setdefault("DEEPFACE_BACKEND_ENGINE", "onnx")
    from deepface.commons import weight_utils
    from deepface.models.demography.onnx.Emotion import WEIGHTS_URL

    try:
        path = weight_utils.download_weights_if_necessary(file_name=WEIGHTS_FILE, source_url=WEIGHTS_URL)
    except ValueError as exc:
        print(
            f"vision: the download failed: {exc}\nvision: copy {WEIGHTS_FILE} from a machine that has it to {target}",
            file=sys.stderr,
        )
        return 1
    import onnxruntime

    session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    shape = session.get_inputs()[0].shape
    print(f"vision: {path} is ready (input {shape}); copy it to the same place on the robot if needed")
    return 0


def check(home: str | None) -> int:
    from services.vision.backends.models import choose_model

    model, reason = choose_model("auto", deepface_home=home)
    print(f'vision: model "auto" uses the {model.describe()}\nvision: {reason}')
    return 0


def run(args: argparse.Namespace) -> int:
    if args.vision_action == "fetch-weights":
        return fetch_weights(args.home)
    return check(args.home)
