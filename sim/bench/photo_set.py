"""The detection-quality set: real photos framed as 640x480 camera images, and how two detectors compare on it.

Why: a faster detector setting (a smaller input, an int8 model) is only worth having if it still finds
what the reference finds. The set is what this project can use without shipping data: the photos
scikit-image ships (the astronaut, Chelsea the cat, the coffee cup, the rocket, the stereo motorcycle
pair, the cameraman, the Hubble field), each placed on a grey 640x480 canvas at full, 0.6 and 0.4 of
its fitting size and mirrored, plus the simulator's rendered frames of the astronaut billboard walking
from 8 m to 2 m (small, far people are what a smaller input loses first).

``recall(reference, candidate)``: the share of the reference's boxes (score >= 0.5) that the candidate
finds again with the same class and IoU >= 0.5 (issue 16's rule).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from perception.types import Box, Detection

WIDTH, HEIGHT = 640, 480
SCALES = (1.0, 0.6, 0.4)
REFERENCE_SCORE = 0.5
MATCH_IOU = 0.5
WALK_RANGES_M = tuple(np.round(np.linspace(8.0, 2.0, 13), 2))


@dataclass(frozen=True)
class Image:
    """One test image: a name that says where it came from, and the RGB pixels."""

    name: str
    rgb: np.ndarray


def _photos() -> dict[str, np.ndarray]:
    from skimage import data

    left, right = data.stereo_motorcycle()[:2]
    return {"astronaut": data.astronaut(), "chelsea": data.chelsea(), "coffee": data.coffee(),
            "rocket": data.rocket(), "motorcycle_left": left, "motorcycle_right": right,
            "cameraman": np.repeat(data.camera()[:, :, None], 3, axis=2), "hubble": data.hubble_deep_field()[:, :, :3]}


def _framed(photo: np.ndarray, scale: float, mirrored: bool) -> np.ndarray:
    from skimage.transform import rescale

    h, w = photo.shape[:2]
    f = min(HEIGHT / h, WIDTH / w) * scale
    small = rescale(photo, f, channel_axis=2, anti_aliasing=True, preserve_range=True)
    small = np.clip(small + 0.5, 0, 255).astype(np.uint8)[:HEIGHT, :WIDTH]
    if mirrored:
        small = small[:, ::-1]
    canvas = np.full((HEIGHT, WIDTH, 3), 114, np.uint8)
    y = (HEIGHT - small.shape[0]) // 2
    x = (WIDTH - small.shape[1]) // (3 if mirrored else 2)  # not always centred: letterbox edges differ
    canvas[y:y + small.shape[0], x:x + small.shape[1]] = small
    return canvas


def photo_images() -> list[Image]:
    """The real photos, each at every scale, plain and mirrored (48 images)."""
    return [Image(f"{name}@{scale:g}{'-mirrored' if mirrored else ''}", _framed(photo, scale, mirrored))
            for name, photo in _photos().items() for scale in SCALES for mirrored in (False, True)]


def walk_images() -> list[Image]:
    """The simulator's camera (0.5 m high) looking at the astronaut billboard from 8 m to 2 m (13 images)."""
    from sim.sensors.camera import CameraPose, SceneObject, SyntheticCamera

    cam = SyntheticCamera(seed=0)
    out = []
    for r in WALK_RANGES_M:
        frame = cam.render([SceneObject("person", (float(r), 0.0, 0.85), 1.7)], pose=CameraPose(0.0, 0.0, 0.5))
        out.append(Image(f"walk@{r:g}m", frame.color))
    return out


def quality_set() -> list[Image]:
    return photo_images() + walk_images()


def iou(a: Box, b: Box) -> float:
    ix = max(0.0, min(a.cx + a.w / 2, b.cx + b.w / 2) - max(a.cx - a.w / 2, b.cx - b.w / 2))
    iy = max(0.0, min(a.cy + a.h / 2, b.cy + b.h / 2) - max(a.cy - a.h / 2, b.cy - b.h / 2))
    inter = ix * iy
    union = a.w * a.h + b.w * b.h - inter
    return inter / union if union > 0 else 0.0


@dataclass(frozen=True)
class Recall:
    """How many reference boxes were found again, and which were not (image: class score)."""

    found: int
    total: int
    missed: tuple[str, ...]

    @property
    def share(self) -> float:
        return self.found / self.total if self.total else float("nan")

    def __str__(self) -> str:
        return f"{self.found}/{self.total} = {self.share:.1%}"


def reference_boxes(detections: Iterable[Detection]) -> list[Detection]:
    return [d for d in detections if d.score >= REFERENCE_SCORE]


def recall(images: Sequence[Image], reference: Sequence[Sequence[Detection]],
           detect: Callable[[np.ndarray], list[Detection]]) -> Recall:
    """``reference[i]``: the reference detector's boxes in ``images[i]`` (already >= 0.5); ``detect``: the
    candidate, run at its own score threshold (a box found at 0.45 is found)."""
    found, total, missed = 0, 0, []
    for image, ref in zip(images, reference):
        got = detect(image.rgb)
        for d in ref:
            total += 1
            if any(g.class_name == d.class_name and iou(g.box, d.box) >= MATCH_IOU for g in got):
                found += 1
            else:
                missed.append(f"{image.name}: {d.class_name} {d.score:.2f}")
    return Recall(found, total, tuple(missed))
