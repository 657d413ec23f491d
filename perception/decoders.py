"""Output layouts of YOLO-family ONNX exports: raw output -> candidate boxes and per-class scores.

Each layout is a small class behind the ``Decoder`` protocol, chosen by name from ``DECODERS`` (or from the
output shape by ``infer_layout``). A decoder also says how its network wants the input prepared, because
the families differ there too: YOLOX takes BGR 0-255 letterboxed top-left; ultralytics (v5, v8, 11) takes
RGB 0-1 letterboxed centred. All boxes here are corners (x1, y1, x2, y2) in network-input pixels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

STRIDES: tuple[int, ...] = (8, 16, 32)


@dataclass(frozen=True)
class Preprocess:
    """How to turn an image into the network input: channel order, value scale, letterbox placement."""

    bgr: bool
    scale: float
    centre: bool
    pad_value: float = 114.0


YOLOX_PRE = Preprocess(bgr=True, scale=1.0, centre=False)
ULTRALYTICS_PRE = Preprocess(bgr=False, scale=1.0 / 255.0, centre=True)


class Decoder(Protocol):
    """One output layout. ``decode`` returns (boxes (N, 4) corners, class scores (N, C)) in input pixels."""

    name: str
    preprocess: Preprocess

    def num_classes(self, shape: tuple[int, ...]) -> int:
        """Classes in an output of ``shape``; ValueError when this layout cannot have that shape."""

    def decode(self, output: np.ndarray, min_score: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Boxes and per-class scores (objectness folded in) of the rows whose best score reaches
        ``min_score``; the rest are dropped before any per-row work (most of a frame's 3549-8400 rows)."""


def grid_cells(input_hw: tuple[int, int], strides: tuple[int, ...] = STRIDES) -> int:
    """Anchor points of an anchor-free head over strides 8/16/32 (3549 at 416x416, 8400 at 640x640)."""
    h, w = input_hw
    return sum((h // s) * (w // s) for s in strides)


def _corners(cxcywh: np.ndarray) -> np.ndarray:
    half = cxcywh[:, 2:4] / 2.0
    return np.concatenate([cxcywh[:, 0:2] - half, cxcywh[:, 0:2] + half], axis=1)


def _rank3(shape: tuple[int, ...], name: str) -> None:
    if len(shape) != 3 or shape[0] != 1:
        raise ValueError(f"{name} output must be [1, ., .], got {list(shape)}")


class YoloxDecoder:
    """YOLOX raw head [1, G, 5+C]: per grid cell (dx, dy, log w, log h, obj, classes), sigmoids applied.

    xy = (p_xy + grid_xy) * stride; wh = exp(p_wh) * stride; score = obj * class (PROVENANCE.md).
    """

    name = "yolox"
    preprocess = YOLOX_PRE

    def __init__(self, input_hw: tuple[int, int], strides: tuple[int, ...] = STRIDES) -> None:
        grids, steps = [], []
        h, w = input_hw
        for s in strides:
            gy, gx = np.mgrid[0:h // s, 0:w // s]
            grids.append(np.stack([gx.ravel(), gy.ravel()], axis=1))
            steps.append(np.full(gx.size, s))
        self._grid = np.concatenate(grids).astype(np.float32)
        self._stride = np.concatenate(steps).astype(np.float32)[:, None]

    def num_classes(self, shape: tuple[int, ...]) -> int:
        _rank3(shape, self.name)
        if shape[1] != self._grid.shape[0] or shape[2] <= 5:
            raise ValueError(f"yolox output must be [1, {self._grid.shape[0]}, 5+C] for this input size, "
                             f"got {list(shape)}")
        return shape[2] - 5

    def decode(self, output: np.ndarray, min_score: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        p = output[0]
        rows = np.flatnonzero(p[:, 5:].max(axis=1) * p[:, 4] >= min_score)
        p = p[rows]
        stride = self._stride[rows]
        xy = (p[:, 0:2] + self._grid[rows]) * stride
        wh = np.exp(np.minimum(p[:, 2:4], 20.0)) * stride
        boxes = _corners(np.concatenate([xy, wh], axis=1))
        return boxes, p[:, 4:5] * p[:, 5:]


class Yolov5Decoder:
    """YOLOv5 [1, N, 5+C]: (cx, cy, w, h) in input pixels, objectness, class scores; score = obj * class."""

    name = "yolov5"
    preprocess = ULTRALYTICS_PRE

    def __init__(self, input_hw: tuple[int, int]) -> None:
        self._input_hw = input_hw

    def num_classes(self, shape: tuple[int, ...]) -> int:
        _rank3(shape, self.name)
        if shape[2] <= 5:
            raise ValueError(f"yolov5 output must be [1, N, 5+C], got {list(shape)}")
        return shape[2] - 5

    def decode(self, output: np.ndarray, min_score: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        p = output[0]
        p = p[np.flatnonzero(p[:, 5:].max(axis=1) * p[:, 4] >= min_score)]
        return _corners(p[:, 0:4]), p[:, 4:5] * p[:, 5:]


class Yolov8Decoder:
    """YOLOv8 / YOLO11 [1, 4+C, N]: (cx, cy, w, h) in input pixels then class scores, no objectness."""

    name = "yolov8"
    preprocess = ULTRALYTICS_PRE

    def __init__(self, input_hw: tuple[int, int]) -> None:
        self._input_hw = input_hw

    def num_classes(self, shape: tuple[int, ...]) -> int:
        _rank3(shape, self.name)
        if shape[1] <= 4:
            raise ValueError(f"yolov8 output must be [1, 4+C, N], got {list(shape)}")
        return shape[1] - 4

    def decode(self, output: np.ndarray, min_score: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        p = output[0]
        p = p[:, np.flatnonzero(p[4:].max(axis=0) >= min_score)].T
        return _corners(p[:, 0:4]), p[:, 4:]


DECODERS: dict[str, type] = {"yolox": YoloxDecoder, "yolov5": Yolov5Decoder, "yolov8": Yolov8Decoder}


def infer_layout(shape: tuple[int, ...], input_hw: tuple[int, int], num_names: int) -> str:
    """Pick the layout from the output shape: G anchor-free cells -> yolox [1,G,5+C] or yolov8 [1,4+C,G];
    3G anchors -> yolov5 [1,3G,5+C]. When a shape fits two layouts the class-name count decides."""
    _rank3(shape, "detector")
    g = grid_cells(input_hw)
    fits: dict[str, int] = {}
    if shape[1] == g and shape[2] > 5:
        fits["yolox"] = shape[2] - 5
    if shape[1] == 3 * g and shape[2] > 5:
        fits["yolov5"] = shape[2] - 5
    if shape[2] == g and shape[1] > 4:
        fits["yolov8"] = shape[1] - 4
    if len(fits) > 1:
        fits = {k: c for k, c in fits.items() if c == num_names} or fits
    if len(fits) == 1:
        return next(iter(fits))
    if not fits:
        raise ValueError(
            f"output shape {list(shape)} matches no known layout for input {input_hw[0]}x{input_hw[1]} "
            f"(yolox [1,{g},5+C], yolov5 [1,{3 * g},5+C], yolov8 [1,4+C,{g}]); set detector.layout")
    raise ValueError(f"output shape {list(shape)} fits {sorted(fits)}; set detector.layout")
