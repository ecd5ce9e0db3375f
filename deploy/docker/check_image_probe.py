"""What deploy/check-image.sh runs inside the image (mounted read-only, run by the image's Python).

  wheels                      each robot extra's wheel imports on this architecture; pip check
  light PHOTO [--threads N] [--no-xnnpack]
                              the light emotion model (LiteRT) on a photograph; prints the emotion
  deepface HOME PHOTO [--stand-in]
                              DeepFace through ONNX Runtime with the weights in HOME; prints the emotion
                              (--stand-in: weights of the real model's shape, their own digest pinned)
  --expect EMOTION            (before light/deepface) exit 1 unless the model gives EMOTION

Each prints one line a check and exits non-zero if one failed. Timeouts are the caller's.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import platform
import subprocess
import sys
import time
from pathlib import Path


def version(distribution: str) -> str:
    return importlib.metadata.version(distribution)


def check_wheels() -> int:
    failed = 0

    def report(name: str, probe) -> None:  # noqa: ANN001 (a callable giving the line's detail)
        nonlocal failed
        started = time.monotonic()
        try:
            detail = probe()
        except Exception as exc:  # every failure is the finding, whatever its type
            failed += 1
            print(f"wheel {name}: FAILED: {type(exc).__name__}: {exc}", flush=True)
            return
        print(f"wheel {name}: ok {detail} ({time.monotonic() - started:.1f} s)", flush=True)

    def opencv() -> str:
        import cv2

        if not hasattr(cv2, "face"):
            raise ImportError("cv2 has no contrib module 'face' (the plain build overwrote the contrib one)")
        return f"{cv2.__version__}, contrib (cv2.face)"

    def onnxruntime() -> str:
        import onnxruntime as ort

        return f"{ort.__version__}, providers {ort.get_available_providers()}"

    def litert() -> str:
        from ai_edge_litert.interpreter import Interpreter  # noqa: F401 (the import is the check)

        return version("ai-edge-litert")

    def deepface() -> str:
        requirements = [
            r.split(";")[0].split("[")[0] for r in importlib.metadata.requires("deepface") or [] if "extra ==" not in r
        ]
        names = [importlib.metadata.Distribution.from_name(_name(r)).metadata["Name"] for r in requirements]
        from deepface import DeepFace  # noqa: F401 (the import is the check)

        return f"{version('deepface')}, its {len(names)} dependencies installed"

    def pyaudio() -> str:
        import pyaudio as pa

        return f"{version('pyaudio')}, compiled against {pa.get_portaudio_version_text()}"

    def rpi_gpio() -> str:
        # importing RPi.GPIO off a Raspberry Pi raises; finding its compiled module is the check
        spec = importlib.util.find_spec("RPi._GPIO")
        if spec is None or not str(spec.origin).endswith(".so"):
            raise ImportError("rpi-gpio has no compiled module RPi._GPIO")
        return f"{version('rpi-gpio')}, compiled ({Path(str(spec.origin)).name})"

    print(f"machine {platform.machine()}, Python {platform.python_version()}", flush=True)
    report("opencv-contrib-python-headless", opencv)
    report("onnxruntime", onnxruntime)
    report("ai-edge-litert", litert)
    report("deepface", deepface)
    report("pyaudio", pyaudio)
    if platform.machine() in ("aarch64", "armv7l"):
        report("rpi-gpio", rpi_gpio)
    pip = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True)
    kept = kept_requirements()
    broken = [line for line in pip.stdout.splitlines() if line.strip() and not _on_purpose(line, kept)]
    exempt = ", ".join(f"{name} {ver}" for name, ver in sorted(kept)) or "none"
    print(
        f"pip check: {'FAILED: ' + '; '.join(broken) if broken else 'ok'} (metadata the lock rewrites: {exempt})",
        flush=True,
    )
    return 1 if failed or broken else 0


def _canonical(name: str) -> str:
    return name.strip().lower().replace("_", "-").replace(".", "-")


#: the project's source: beside this file in a checkout, /opt/manami in the image (the Dockerfile's COPY)
PYPROJECTS = (
    *(folder / "pyproject.toml" for folder in Path(__file__).resolve().parents[2:3]),  # none for /probe.py
    Path("/opt/manami/pyproject.toml"),
)


def kept_requirements() -> dict[tuple[str, str], set[str]]:
    """The packages whose metadata pyproject.toml's lock rewrites ([[tool.uv.dependency-metadata]]),
    each with what it still requires here (unconditionally); whatever else pip check misses is meant."""
    import tomllib

    path = next((p for p in PYPROJECTS if p.is_file()), None)
    if path is None:
        return {}
    overrides = tomllib.loads(path.read_text()).get("tool", {}).get("uv", {}).get("dependency-metadata", [])
    return {
        (_canonical(entry["name"]), entry["version"]): {
            _canonical(_name(r)) for r in entry.get("requires-dist", []) if ";" not in r
        }
        for entry in overrides
    }


def _on_purpose(line: str, kept: dict[tuple[str, str], set[str]]) -> bool:
    """A pip check line ``NAME VERSION requires DEP, which is not installed.`` that the lock meant."""
    words = line.split()
    if len(words) < 4 or words[2] != "requires":
        return False
    key = (_canonical(words[0]), words[1])
    return key in kept and _canonical(_name(words[3].rstrip(","))) not in kept[key]


def _name(requirement: str) -> str:
    for stop in "<>=!~ (":
        requirement = requirement.split(stop)[0]
    return requirement.strip()


def check_light(photo: str, threads: int, xnnpack: bool) -> str:
    import cv2

    from services.vision.backends import light

    model = light.LightEmotionModel(threads=threads)
    if not xnnpack:
        # LiteRT applies XNNPACK by default; this resolver leaves it out (the reference kernels)
        from ai_edge_litert.interpreter import Interpreter, OpResolverType

        def interpreter_class():  # noqa: ANN202
            return lambda **kw: Interpreter(
                **kw, experimental_op_resolver_type=OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES
            )

        light._interpreter_class = interpreter_class
    started = time.monotonic()
    model.load()
    loaded = time.monotonic()
    emotion = model.analyze(cv2.imread(photo))
    print(
        f"light model ({'XNNPACK' if xnnpack else 'no XNNPACK'}, {threads} thread(s)): {emotion.value} "
        f"(load {loaded - started:.2f} s, analysis {time.monotonic() - loaded:.2f} s)",
        flush=True,
    )
    return emotion.value


def check_deepface(home: str, photo: str, stand_in: bool) -> str:
    import dataclasses

    import cv2

    from services.common.model_files import file_sha256
    from services.vision.backends import deepface_model

    pin = deepface_model.WEIGHTS
    if stand_in:  # weights of the real model's shape, not the real file: their own digest stands in for the pin
        pin = dataclasses.replace(pin, sha256=file_sha256(deepface_model.weights_path(home)))
    model = deepface_model.DeepFaceEmotionModel(deepface_home=home, pin=pin)
    started = time.monotonic()
    model.load()
    loaded = time.monotonic()
    emotion = model.analyze(cv2.imread(photo))
    print(
        f"deepface (ONNX Runtime): {emotion.value} (load {loaded - started:.2f} s, "
        f"analysis {time.monotonic() - loaded:.2f} s)",
        flush=True,
    )
    return emotion.value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--expect", help="exit 1 unless the model gives this emotion")
    actions = parser.add_subparsers(dest="action", required=True)
    actions.add_parser("wheels")
    light = actions.add_parser("light")
    light.add_argument("photo")
    light.add_argument("--threads", type=int, default=1)
    light.add_argument("--no-xnnpack", action="store_true")
    deepface = actions.add_parser("deepface")
    deepface.add_argument("home")
    deepface.add_argument("photo")
    deepface.add_argument("--stand-in", action="store_true", help="the weights are a stand-in: pin their own digest")
    args = parser.parse_args(argv)
    if args.action == "wheels":
        return check_wheels()
    if args.action == "light":
        emotion = check_light(args.photo, args.threads, not args.no_xnnpack)
    else:
        emotion = check_deepface(args.home, args.photo, args.stand_in)
    if args.expect and emotion != args.expect:
        print(f"expected {args.expect}, got {emotion}", flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
