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


def _label_font(size_px: int):
    """A scalable font for the labels: Pillow's bundled one (FreeType), else its bitmap fallback."""
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except (TypeError, OSError):  # Pillow without FreeType
        return ImageFont.load_default()


def _text_colour(background) -> tuple[int, int, int]:
    """Black on light fills, white on dark ones, so the label stays readable on every class colour."""
    r, g, b = (int(c) for c in background)
    return (0, 0, 0) if 0.299 * r + 0.587 * g + 0.114 * b > 140 else (255, 255, 255)


def draw_detections(image: np.ndarray, detections: Iterable[Detection], names: list[str],
                    thickness_px: int = 3, labels: bool = True) -> np.ndarray:
    """A copy of ``image`` with each box outlined in its class colour and, with ``labels``, "class 0.91" on a
    filled tag above the box (inside it when the box touches the top edge), so neighbours can be told apart."""
    from skimage.draw import rectangle_perimeter

    out = image.copy()
    h, w = out.shape[:2]
    tags = []
    for d in detections:
        x1, y1, x2, y2 = d.box.corners
        idx = names.index(d.class_name) if d.class_name in names else 0
        colour = PALETTE[idx % len(PALETTE)]
        for t in range(thickness_px):
            rr, cc = rectangle_perimeter((y1 + t, x1 + t), end=(y2 - t, x2 - t), shape=(h, w), clip=True)
            out[rr, cc] = colour
        tags.append((f"{d.class_name} {d.score:.2f}", x1, y1, tuple(int(c) for c in colour)))
    if not labels or not tags:
        return out
    from PIL import Image, ImageDraw

    canvas = Image.fromarray(out)
    pen = ImageDraw.Draw(canvas)
    font = _label_font(max(11, min(h, w) // 32))
    for text, x1, y1, colour in tags:
        left, top, right, bottom = pen.textbbox((0, 0), text, font=font)
        tw, th = right - left + 6, bottom - top + 4
        x = int(min(max(x1, 0), max(w - tw, 0)))
        y = int(y1 - th) if y1 - th >= 0 else int(max(y1, 0))
        pen.rectangle((x, y, x + tw - 1, y + th - 1), fill=colour)
        pen.text((x + 3 - left, y + 2 - top), text, fill=_text_colour(colour), font=font)
    return np.asarray(canvas).copy()


def summary_line(path: Path, image: np.ndarray, detections: list[Detection], elapsed_ms: float) -> str:
    """One human line per image, as ``yolo predict`` prints: "photo.png: 640x480 1 person 0.91, 2 cup 0.55, 12.3 ms"
    (a class's count and its best score)."""
    counts: dict[str, list[float]] = {}
    for d in detections:
        counts.setdefault(d.class_name, []).append(d.score)
    found = ", ".join(f"{len(s)} {name} {max(s):.2f}" for name, s in
                      sorted(counts.items(), key=lambda kv: -max(kv[1]))) or "no detections"
    return f"{path.name}: {image.shape[1]}x{image.shape[0]} {found}, {elapsed_ms:.1f} ms"


def result_line(path: Path, image: Optional[np.ndarray], detections: list[Detection]) -> dict:
    return {
        "file": str(path),
        "width": int(image.shape[1]) if image is not None else None,
        "height": int(image.shape[0]) if image is not None else None,
        "boxes": [[round(v, 2) for v in d.box.corners] for d in detections],
        "classes": [d.class_name for d in detections],
        "scores": [round(d.score, 4) for d in detections],
    }


#: What a directory argument contributes: the files whose suffix an image reader knows.
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".gif"})


def expand_inputs(names: Iterable[str]) -> list[Path]:
    """Files, directories (their images, sorted, not recursive) and globs (``'photos/*.jpg'``, quoted so the
    shell leaves it to us) as one list of paths. A name that matches nothing stays, so it gets its error line."""
    import glob

    paths: list[Path] = []
    for name in names:
        path = Path(name)
        if path.is_dir():
            paths.extend(sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES))
        elif not path.exists() and glob.has_magic(name):
            paths.extend(Path(p) for p in sorted(glob.glob(name)) if Path(p).is_file())
        else:
            paths.append(path)
    return paths


def detect_files(detector: Detector, paths: Iterable[str], out: TextIO, save_dir: Optional[str] = None,
                 summary: Optional[TextIO] = None) -> int:
    """Print one JSON line per image on ``out`` and, on ``summary``, one human line; an unreadable image gets an
    ``error`` line. Exit status 1 if any failed, 2 if the names matched no file at all."""
    import time

    import imageio.v3 as iio

    files = expand_inputs(paths)
    if not files:
        print(f"deepspatial: detect: no image files in {' '.join(paths)}", file=summary or out)
        return 2
    status = 0
    save = Path(save_dir) if save_dir else None
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
    for path in files:
        try:
            image = read_rgb(path)
        except Exception as err:  # any reader failure is that file's problem, not the run's
            print(json.dumps({"file": str(path), "error": f"cannot read image: {err}"}), file=out, flush=True)
            status = 1
            continue
        started = time.perf_counter()
        detections = detector.detect(image)
        elapsed_ms = (time.perf_counter() - started) * 1e3
        line = result_line(path, image, detections)
        if save is not None:
            target = save / f"{path.stem}_det.png"
            iio.imwrite(target, draw_detections(image, detections, detector.names))
            line["saved"] = str(target)
        print(json.dumps(line), file=out, flush=True)
        if summary is not None:
            print(summary_line(path, image, detections, elapsed_ms), file=summary, flush=True)
    return status
