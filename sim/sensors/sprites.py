"""Billboard sprites cut out of real photos that scikit-image ships (so the detector sees real texture).

A sprite is a premultiplied RGBA image (float32, 0-255 colour, 0-1 alpha) with a mip pyramid (2x2 box
averages) so the camera can sample it at any distance without aliasing, and a default physical height. The cut-outs are hand-drawn
polygons/ellipses over the photos with a slightly blurred edge (no learned segmentation needed):

- ``person``: the astronaut of ``skimage.data.astronaut()`` (head, collar and suit; flag and the
  helmet's outer part left out). The photo is a half-length portrait; its default height is that of
  a standing adult (1.7 m) so that its apparent size at a given range matches a real person's.
- ``cat``: ``skimage.data.chelsea()`` as a photo panel (0.3 m), its own blurred background kept: an
  elliptical cut-out of the head reads as a donut to YOLOX-Nano, the panel as a cat (0.79 at 0.8 m).
- ``cup``: the cup, saucer and a margin of table from ``skimage.data.coffee()`` (0.15 m); the table
  context is what lets a nano model call it a cup (0.79 at 0.4 m, 0.74 at 0.6 m, nothing at 0.8 m).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

# Outline of the astronaut in the 512x512 photo, (x, y) pixels, clockwise from the top of the hair.
ASTRONAUT_OUTLINE = (
    (160, 60), (175, 30), (205, 15), (240, 14), (275, 25), (295, 50), (302, 90), (300, 120), (272, 127),
    (259, 132), (257, 160), (254, 176), (277, 183), (297, 200), (304, 222), (305, 250), (330, 262), (352, 285), (362, 330),
    (366, 400), (368, 511), (20, 511), (18, 420), (22, 340), (28, 300), (45, 268), (80, 250), (112, 235),
    (113, 200), (125, 170), (150, 156), (178, 150), (190, 140), (182, 126), (158, 118), (153, 90),
)


@dataclass(frozen=True)
class Sprite:
    """A cut-out: ``levels[k]`` = (premultiplied colour HxWx3, alpha HxWx1), float32, at 1/2^k size.

    Colour and alpha are separate contiguous arrays: compositing on strided RGBA views costs 3x more.
    """

    class_name: str
    height_m: float
    levels: tuple[tuple[np.ndarray, np.ndarray], ...]

    @property
    def aspect(self) -> float:
        """Width / height of the cut-out."""
        h, w = self.levels[0][1].shape[:2]
        return w / h

    @property
    def size_px(self) -> tuple[int, int]:
        """(height, width) of the full-size cut-out."""
        h, w = self.levels[0][1].shape[:2]
        return h, w


def _half(img: np.ndarray) -> np.ndarray:
    h, w = (img.shape[0] // 2) * 2, (img.shape[1] // 2) * 2
    v = img[:h, :w]
    return 0.25 * (v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2])


def make_sprite(class_name: str, rgb: np.ndarray, alpha: np.ndarray, height_m: float) -> Sprite:
    """Crop to the alpha's bounding box (so the billboard centre is the cut-out's centre), build mips."""
    rows, cols = np.nonzero(alpha > 0.5)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    a = np.ascontiguousarray(alpha[r0:r1, c0:c1], dtype=np.float32)[:, :, None]
    levels = [(np.ascontiguousarray(np.asarray(rgb[r0:r1, c0:c1], dtype=np.float32) * a), a)]
    while min(levels[-1][1].shape[:2]) >= 8:
        levels.append(tuple(np.ascontiguousarray(_half(x)) for x in levels[-1]))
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
    from skimage import data

    img = data.chelsea()
    mask = np.zeros(img.shape[:2], bool)
    mask[:, :400] = True  # the whole head; the empty right strip left out
    return make_sprite("cat", img, _soft(mask), 0.3)


@functools.lru_cache(maxsize=None)
def cup() -> Sprite:
    from skimage import data

    img = data.coffee()
    mask = np.zeros(img.shape[:2], bool)
    mask[5:395, 60:500] = True  # cup, saucer, spoon and a margin of the table
    return make_sprite("cup", img, _soft(mask), 0.15)


#: Sprite factories by the detector class name they depict.
SPRITES: dict[str, Callable[[], Sprite]] = {"person": astronaut, "cat": cat, "cup": cup}


def sprite_for(class_name: str) -> Sprite:
    try:
        return SPRITES[class_name]()
    except KeyError:
        raise ValueError(f"no sprite for class {class_name!r}; have {sorted(SPRITES)}") from None
