"""What a robot's camera sees, made from real photographs: the frames face finding is tested and measured on.

The photographs are ones that public packages redistribute, each with its licence:

- scikit-image's ``astronaut.png``: NASA's portrait of astronaut Eileen Collins, public domain
  ("No known copyright restrictions, released into the public domain", ``skimage.data.astronaut``);
- matplotlib's ``grace_hopper.jpg`` (``mpl-data/sample_data``): the U.S. Navy's portrait of Rear
  Admiral Grace Hopper, a work of the U.S. government, public domain;
- without a face, from scikit-image: ``coffee`` (CC0, Rachel Michetti), ``rocket`` (SpaceX, public
  domain), ``chelsea`` (a cat, CC0, Stefan van der Walt), ``brick`` (CC0 Textures, CC0) and
  ``coins`` (Greek coins from Pompeii, Brooklyn Museum, no known copyright restrictions).

Each condition is made from a portrait by one affine warp (scale, turn, shift; the edges
replicated) into the camera's frame, then one change of the pixels:

- ``near``: the face 3/4 of the frame wide, so it fills the frame's height (a child at the robot);
- ``far``: the face 1/10 of the frame wide (about 2 m from a 60-degree camera);
- ``tilt+30`` / ``tilt-30``: the standard framing (the face 1/4 of the frame wide), turned 30 degrees;
- ``dim``: the standard framing at 1/4 of its brightness; ``noisy``: with Gaussian noise of
  standard deviation 25 (seeded); ``jpeg30``: through JPEG at quality 30;
- ``320x240`` and ``far 320x240``: the standard and far framings from a 320 x 240 camera.

The frames are 640 x 480 unless named otherwise. Each comes with where the face's centre is in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Box = tuple[int, int, int, int]  # x, y, width, height

#: each portrait's face box in the photograph (pixels: YuNet's box on it, checked by eye)
PORTRAIT_FACES: dict[str, Box] = {"astronaut": (178, 62, 90, 112), "grace_hopper": (182, 120, 170, 212)}
FACELESS = ("coffee", "rocket", "chelsea", "brick", "coins")
CONDITIONS = ("near", "far", "tilt+30", "tilt-30", "dim", "noisy", "jpeg30", "320x240", "far 320x240")
FRAME = (640, 480)
SMALL_FRAME = (320, 240)
STANDARD_FACE = 0.25  # of the frame's width
NOISE_SEED = 20


@dataclass(frozen=True)
class CameraFrame:
    photo: str
    condition: str
    image: np.ndarray  # BGR
    face_centre: tuple[float, float] | None  # None: a photograph without a face


def photograph(name: str) -> np.ndarray:
    """A photograph named above as a BGR image (scikit-image's, or matplotlib's Grace Hopper)."""
    import cv2

    if name == "grace_hopper":
        from matplotlib import cbook

        image = cv2.imread(str(cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)), cv2.IMREAD_COLOR)
        if image is None:
            raise OSError("matplotlib's sample photograph grace_hopper.jpg cannot be read")
        return image
    from skimage import data

    pixels = np.asarray(getattr(data, name)(), dtype=np.uint8)
    if pixels.ndim == 2:
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR)
    return np.ascontiguousarray(pixels[:, :, 2::-1])  # RGB(A) to BGR


def framed(
    photo: np.ndarray, face: Box, face_fraction: float, degrees: float = 0.0, size: tuple[int, int] = FRAME
) -> tuple[np.ndarray, tuple[float, float]]:
    """``photo`` warped so the face is ``face_fraction`` of the frame wide, turned by ``degrees``
    (counter-clockwise) about its centre, which lands at the frame's centre."""
    import cv2

    x, y, w, h = face
    scale = face_fraction * size[0] / w
    warp = cv2.getRotationMatrix2D((x + w / 2, y + h / 2), degrees, scale)
    warp[0, 2] += size[0] / 2 - (x + w / 2)
    warp[1, 2] += size[1] / 2 - (y + h / 2)
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    image = cv2.warpAffine(photo, warp, size, flags=interpolation, borderMode=cv2.BORDER_REPLICATE)
    return image, (size[0] / 2, size[1] / 2)


def condition_frame(photo: np.ndarray, face: Box, condition: str) -> tuple[np.ndarray, tuple[float, float]]:
    """One of ``CONDITIONS`` made from a portrait, and where the face's centre is in it."""
    import cv2

    if condition == "near":
        return framed(photo, face, 0.75)
    if condition == "far":
        return framed(photo, face, 0.1)
    if condition in ("tilt+30", "tilt-30"):
        return framed(photo, face, STANDARD_FACE, 30.0 if condition == "tilt+30" else -30.0)
    if condition == "320x240":
        return framed(photo, face, STANDARD_FACE, size=SMALL_FRAME)
    if condition == "far 320x240":
        return framed(photo, face, 0.1, size=SMALL_FRAME)
    image, centre = framed(photo, face, STANDARD_FACE)
    if condition == "dim":
        return (image * 0.25).astype(np.uint8), centre
    if condition == "noisy":
        noise = np.random.default_rng(NOISE_SEED).normal(0.0, 25.0, image.shape)
        return np.clip(image + noise, 0, 255).astype(np.uint8), centre
    if condition == "jpeg30":
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 30])
        decoded = cv2.imdecode(jpeg, cv2.IMREAD_COLOR) if ok else None
        if decoded is None:
            raise OSError("OpenCV cannot encode and decode a JPEG")
        return decoded, centre
    raise ValueError(f"no camera condition {condition!r}; expected one of {', '.join(CONDITIONS)}")


def camera_frames() -> list[CameraFrame]:
    """Every portrait in every condition, then each photograph without a face at 640 x 480."""
    import cv2

    frames = []
    for name, face in PORTRAIT_FACES.items():
        photo = photograph(name)
        for condition in CONDITIONS:
            image, centre = condition_frame(photo, face, condition)
            frames.append(CameraFrame(name, condition, image, centre))
    for name in FACELESS:
        image = cv2.resize(photograph(name), FRAME, interpolation=cv2.INTER_AREA)
        frames.append(CameraFrame(name, "no face", image, None))
    return frames


def box_holds(box: Box | None, point: tuple[float, float]) -> bool:
    """Whether a found box holds the face's centre (a box elsewhere found some other thing)."""
    if box is None:
        return False
    x, y, w, h = box
    return x <= point[0] <= x + w and y <= point[1] <= y + h
