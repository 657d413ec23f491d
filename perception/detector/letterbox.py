"""Placing a camera image into the network input: the letterbox, a planar bilinear resize and an exact halving.

Numpy only, into preallocated buffers (``Workspace``): a frame allocates nothing.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional

import numpy as np

from perception.decoders import Preprocess


@dataclass(frozen=True)
class Letterbox:
    """How an image was placed into the network input: input = image * scale + (pad_x, pad_y)."""

    scale: float
    pad_x: float
    pad_y: float
    image_w: int
    image_h: int

    def to_image(self, boxes_xyxy: np.ndarray) -> np.ndarray:
        """Input-pixel corners (N, 4) -> original-image corners, clipped to the image."""
        out = np.empty_like(boxes_xyxy, dtype=np.float64)
        out[:, 0::2] = (boxes_xyxy[:, 0::2] - self.pad_x) / self.scale
        out[:, 1::2] = (boxes_xyxy[:, 1::2] - self.pad_y) / self.scale
        np.clip(out[:, 0::2], 0.0, self.image_w, out=out[:, 0::2])
        np.clip(out[:, 1::2], 0.0, self.image_h, out=out[:, 1::2])
        return out


@functools.lru_cache(maxsize=16)
def _bilinear_taps(h: int, w: int, out_h: int, out_w: int):
    """Source rows/columns and weights of a half-pixel-centre bilinear resize (cv2.INTER_LINEAR's grid)."""
    ys = np.clip((np.arange(out_h, dtype=np.float64) + 0.5) * (h / out_h) - 0.5, 0, h - 1)
    xs = np.clip((np.arange(out_w, dtype=np.float64) + 0.5) * (w / out_w) - 0.5, 0, w - 1)
    y0, x0 = ys.astype(np.intp), xs.astype(np.intp)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    wy = (ys - y0).astype(np.float32)[None, :, None]
    wx = (xs - x0).astype(np.float32)[None, None, :]
    return y0, y1, wy, x0, x1, wx


class Workspace:
    """Per-geometry scratch buffers, so a frame allocates nothing: fresh multi-MB arrays every frame
    cost page faults that tripled the letterbox time here."""

    def __init__(self) -> None:
        self._buffers: dict = {}

    def get(self, name: str, shape: tuple, dtype) -> np.ndarray:
        key = (name, shape, np.dtype(dtype))
        buf = self._buffers.get(key)
        if buf is None:
            if len(self._buffers) > 32:  # the image size changed many times: start over
                self._buffers.clear()
            buf = self._buffers[key] = np.empty(shape, dtype)
        return buf


def resize_bilinear_chw(src: np.ndarray, out: np.ndarray, work: Optional[Workspace] = None) -> None:
    """Bilinear resize of a planar C x H x W uint8 image into the float32 view ``out`` (C x out_h x out_w)."""
    work = work or Workspace()
    c, h, w = src.shape
    oh, ow = out.shape[1], out.shape[2]
    y0, y1, wy, x0, x1, wx = _bilinear_taps(h, w, oh, ow)
    gathered = work.get("gathered", (c, oh, w), src.dtype)
    rows = work.get("rows", (c, oh, w), np.float32)
    bottom = work.get("bottom", (c, oh, w), np.float32)
    np.take(src, y0, axis=1, out=gathered)
    np.copyto(rows, gathered)
    np.take(src, y1, axis=1, out=gathered)
    np.copyto(bottom, gathered)
    bottom -= rows
    bottom *= wy
    rows += bottom  # rows = top + (bottom - top) * wy
    left = work.get("left", (c, oh, ow), np.float32)
    right = work.get("right", (c, oh, ow), np.float32)
    np.take(rows, x0, axis=2, out=left)
    np.take(rows, x1, axis=2, out=right)
    right -= left
    right *= wx
    np.add(left, right, out=out)  # out = left + (right - left) * wx


def halve_chw(src: np.ndarray, out: np.ndarray, work: Workspace) -> None:
    """Exactly half size (640x480 -> 320x240) of a planar C x H x W uint8 image: the half-pixel bilinear grid
    then samples each 2x2 block's centre, i.e. its mean. Summed in uint16 on planar rows it is the same float32
    result as ``resize_bilinear_chw`` at a fifth of its cost (measured: 0.8 vs 4 ms)."""
    c, h, w = src.shape[0], src.shape[1] // 2, src.shape[2] // 2
    rows = work.get("row_pairs", (c, h, 2 * w), np.uint16)
    np.add(src[:, 0::2], src[:, 1::2], out=rows, dtype=np.uint16)
    acc = work.get("blocks", (c, h, w), np.uint16)
    np.add(rows[:, :, 0::2], rows[:, :, 1::2], out=acc)
    np.multiply(acc, np.float32(0.25), out=out)


def letterbox_into(image: np.ndarray, blob: np.ndarray, pre: Preprocess, *,
                   flip_channels: bool = False, work: Optional[Workspace] = None) -> "Letterbox":
    """Scale ``image`` (HxWx3 uint8) to fit the network input ``blob`` (1x3xHxW float32, written in place)
    keeping its aspect; pad the rest with ``pre.pad_value``; multiply by ``pre.scale``.

    YOLOX pads bottom/right (image in the top-left corner, size int(w*r) as its reference code does);
    ultralytics centres the image (size round(w*r), padding split as its LetterBox does).
    """
    work = work or Workspace()
    in_h, in_w = blob.shape[2], blob.shape[3]
    h, w = image.shape[:2]
    r = min(in_h / h, in_w / w)
    if pre.centre:
        new_w, new_h = max(1, int(round(w * r))), max(1, int(round(h * r)))
        pad_x, pad_y = int(round((in_w - new_w) / 2 - 0.1)), int(round((in_h - new_h) / 2 - 0.1))
    else:
        new_w, new_h = max(1, min(in_w, int(w * r))), max(1, min(in_h, int(h * r)))
        pad_x = pad_y = 0
    blob.fill(pre.pad_value)
    view = blob[0, :, pad_y:pad_y + new_h, pad_x:pad_x + new_w]
    planar = image.transpose(2, 0, 1)
    src = work.get("planar", planar.shape, image.dtype)
    np.copyto(src, planar[::-1] if flip_channels else planar)
    if (2 * new_w, 2 * new_h) == (w, h):
        halve_chw(src, view, work)
    else:
        resize_bilinear_chw(src, view, work)
    if pre.scale != 1.0:
        blob *= np.float32(pre.scale)
    return Letterbox(r, float(pad_x), float(pad_y), w, h)


def letterbox(image: np.ndarray, input_hw: tuple[int, int], pre: Preprocess, *,
              flip_channels: bool = False) -> tuple[np.ndarray, "Letterbox"]:
    """``letterbox_into`` a fresh 1x3xHxW float32 network input; returns it and the mapping back."""
    blob = np.empty((1, 3, *input_hw), dtype=np.float32)
    return blob, letterbox_into(image, blob, pre, flip_channels=flip_channels)
