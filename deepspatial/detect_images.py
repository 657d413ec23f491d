"""`deepspatial detect`: run the detector on image files, one JSON line each, optionally annotated copies.

The quick check a user runs on a new model or a new camera before wiring it into ROS.
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Iterable, Optional, TextIO

import numpy as np

from perception.detector import Detector
from perception.types import Detection

# Distinct, saturated colours; a class keeps its colour across images (index into the model's names).
PALETTE = np.array([
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 190), (0, 128, 128), (170, 110, 40),
], dtype=np.uint8)


def read_rgb(path: Path) -> np.ndarray:
    """An image file as HxWx3 uint8 RGB (grey is replicated, alpha dropped, 16-bit scaled down)."""
    import imageio.v3 as iio

    with warnings.catch_warnings():  # imageio's legacy plugins warn while it probes an unknown file
        warnings.simplefilter("ignore", DeprecationWarning)
        img = np.asarray(iio.imread(path))
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"not a colour or grey image (shape {img.shape})")
    img = img[:, :, :3]
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ValueError(f"unsupported pixel type {img.dtype}")
    return np.ascontiguousarray(img)


def draw_detections(image: np.ndarray, detections: Iterable[Detection], names: list[str],
                    thickness_px: int = 3) -> np.ndarray:
    """A copy of ``image`` with each box outlined in its class colour."""
    from skimage.draw import rectangle_perimeter

    out = image.copy()
    h, w = out.shape[:2]
    for d in detections:
        x1, y1, x2, y2 = d.box.corners
        idx = names.index(d.class_name) if d.class_name in names else 0
        colour = PALETTE[idx % len(PALETTE)]
        for t in range(thickness_px):
            rr, cc = rectangle_perimeter((y1 + t, x1 + t), end=(y2 - t, x2 - t), shape=(h, w), clip=True)
            out[rr, cc] = colour
    return out


def result_line(path: Path, image: Optional[np.ndarray], detections: list[Detection]) -> dict:
    return {
        "file": str(path),
        "width": int(image.shape[1]) if image is not None else None,
        "height": int(image.shape[0]) if image is not None else None,
        "boxes": [[round(v, 2) for v in d.box.corners] for d in detections],
        "classes": [d.class_name for d in detections],
        "scores": [round(d.score, 4) for d in detections],
    }


def detect_files(detector: Detector, paths: Iterable[str], out: TextIO, save_dir: Optional[str] = None) -> int:
    """Print one JSON line per image; an unreadable image gets an ``error`` line. Exit status 1 if any failed."""
    import imageio.v3 as iio

    status = 0
    save = Path(save_dir) if save_dir else None
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
    for name in paths:
        path = Path(name)
        try:
            image = read_rgb(path)
        except Exception as err:  # any reader failure is that file's problem, not the run's
            print(json.dumps({"file": str(path), "error": f"cannot read image: {err}"}), file=out, flush=True)
            status = 1
            continue
        detections = detector.detect(image)
        line = result_line(path, image, detections)
        if save is not None:
            target = save / f"{path.stem}_det.png"
            iio.imwrite(target, draw_detections(image, detections, detector.names))
            line["saved"] = str(target)
        print(json.dumps(line), file=out, flush=True)
    return status
