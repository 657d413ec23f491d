"""Billboard sprites cut out of real photos that scikit-image ships (so the detector sees real texture).

A sprite is a premultiplied RGBA image (float32, 0-255 colour, 0-1 alpha) with a mip pyramid (2x2 box
averages) so the camera can sample it at any distance without aliasing, and a default physical height. The cut-outs are hand-drawn
polygons/ellipses over the photos with a slightly blurred edge (no learned segmentation needed):

- ``person``: the astronaut of ``skimage.data.astronaut()`` (head, collar and suit; flag and the
  helmet's outer part left out). The photo is a half-length portrait; its default height is that of
  a standing adult (1.7 m) so that its apparent size at a given range matches a real person's.
- ``cat``: the head of ``skimage.data.chelsea()`` (0.25 m).
- ``cup``: the cup and saucer of ``skimage.data.coffee()`` (0.12 m).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

# Outline of the astronaut in the 512x512 photo, (x, y) pixels, clockwise from the top of the hair.
ASTRONAUT_OUTLINE = (
    (160, 60), (175, 30), (205, 15), (240, 14), (275, 25), (295, 50), (302, 90), (298, 122), (276, 127),
    (264, 140), (272, 153), (298, 170), (306, 215), (305, 250), (330, 262), (352, 285), (362, 330),
    (366, 400), (368, 511), (20, 511), (18, 420), (22, 340), (28, 300), (45, 268), (80, 250), (112, 235),
    (113, 200), (125, 170), (150, 156), (178, 150), (190, 140), (182, 126), (158, 118), (153, 90),
)


@dataclass(frozen=True)
class Sprite:
    """A cut-out: ``levels[k]`` is the premultiplied RGBA (float32 HxWx4) at 1/2^k of full size."""

    class_name: str
    height_m: float
    levels: tuple[np.ndarray, ...]

    @property
    def aspect(self) -> float:
        """Width / height of the cut-out."""
        h, w = self.levels[0].shape[:2]
        return w / h


def _half(img: np.ndarray) -> np.ndarray:
    h, w = (img.shape[0] // 2) * 2, (img.shape[1] // 2) * 2
    v = img[:h, :w]
    return 0.25 * (v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2])


def make_sprite(class_name: str, rgb: np.ndarray, alpha: np.ndarray, height_m: float) -> Sprite:
    """Crop to the alpha's bounding box (so the billboard centre is the cut-out's centre), build mips."""
    rows, cols = np.nonzero(alpha > 0.5)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    a = np.asarray(alpha[r0:r1, c0:c1], dtype=np.float32)[:, :, None]
    rgba = np.concatenate([np.asarray(rgb[r0:r1, c0:c1], dtype=np.float32) * a, a], axis=2)
    levels = [np.ascontiguousarray(rgba)]
    while min(levels[-1].shape[:2]) >= 8:
        levels.append(np.ascontiguousarray(_half(levels[-1])))
    return Sprite(class_name, float(height_m), tuple(levels))


def _soft(mask: np.ndarray, sigma_px: float = 1.2) -> np.ndarray:
    from skimage.filters import gaussian

    return np.clip(gaussian(mask.astype(np.float32), sigma=sigma_px), 0.0, 1.0)


@functools.lru_cache(maxsize=None)
def astronaut() -> Sprite:
    from skimage import data, draw

    img = data.astronaut()
    poly = np.array(ASTRONAUT_OUTLINE, dtype=float)
    mask = np.zeros(img.shape[:2], bool)
    rr, cc = draw.polygon(poly[:, 1], poly[:, 0], shape=mask.shape)
    mask[rr, cc] = True
    return make_sprite("person", img, _soft(mask), 1.7)


@functools.lru_cache(maxsize=None)
def cat() -> Sprite:
    from skimage import data, draw

    img = data.chelsea()
    mask = np.zeros(img.shape[:2], bool)
    rr, cc = draw.ellipse(165, 200, 160, 195, shape=mask.shape)
    mask[rr, cc] = True
    return make_sprite("cat", img, _soft(mask), 0.25)


@functools.lru_cache(maxsize=None)
def cup() -> Sprite:
    from skimage import data, draw

    img = data.coffee()
    mask = np.zeros(img.shape[:2], bool)
    for r, c, rr_, cr_ in ((235, 278, 148, 202), (110, 290, 95, 120)):  # saucer, then the cup's rim
        rr, cc = draw.ellipse(r, c, rr_, cr_, shape=mask.shape)
        mask[rr, cc] = True
    return make_sprite("cup", img, _soft(mask), 0.12)


#: Sprite factories by the detector class name they depict.
SPRITES: dict[str, Callable[[], Sprite]] = {"person": astronaut, "cat": cat, "cup": cup}


def sprite_for(class_name: str) -> Sprite:
    try:
        return SPRITES[class_name]()
    except KeyError:
        raise ValueError(f"no sprite for class {class_name!r}; have {sorted(SPRITES)}") from None
