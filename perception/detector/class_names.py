"""Which class each output column is: model metadata, else a names file beside the model, else COCO-80."""
from __future__ import annotations

import ast
import json
from pathlib import Path
from typing import Optional

from perception.detector.errors import DetectorError

#: COCO-80 in the order of the shipped YOLOX-Nano's output (its coco_classes.txt); the fallback names.
COCO80: tuple[str, ...] = (
    "person", "bicycle", "car", "motorbike", "aeroplane", "bus", "train", "truck", "boat", "traffic light",
    "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog", "horse", "sheep", "cow",
    "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella", "handbag", "tie", "suitcase", "frisbee",
    "skis", "snowboard", "sports ball", "kite", "baseball bat", "baseball glove", "skateboard", "surfboard",
    "tennis racket", "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "sofa",
    "pottedplant", "bed", "diningtable", "toilet", "tvmonitor", "laptop", "mouse", "remote", "keyboard",
    "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase",
    "scissors", "teddy bear", "hair drier", "toothbrush",
)

#: Names files looked for beside the model, in order (``{stem}`` is the model file's stem).
NAMES_FILES: tuple[str, ...] = ("{stem}.names", "classes.txt", "coco_classes.txt")


def _parse_names(text: str) -> Optional[list[str]]:
    """Names from model metadata: a dict {0: 'person', ...} (ultralytics), a list, JSON, or one per line."""
    text = text.strip()
    if not text:
        return None
    value = None
    for parse in (ast.literal_eval, json.loads):
        try:
            value = parse(text)
            break
        except (ValueError, SyntaxError, TypeError):
            continue
    if isinstance(value, dict):
        try:
            items = sorted((int(k), str(v)) for k, v in value.items())
        except (TypeError, ValueError):
            return None
        if [k for k, _ in items] != list(range(len(items))):
            return None
        return [v for _, v in items]
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    sep = "\n" if "\n" in text else ","
    names = [n.strip() for n in text.split(sep)]
    return names if all(names) else None


def _read_names_file(path: Path) -> list[str]:
    names = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    while names and not names[-1]:
        names.pop()
    if not names or not all(names):
        raise DetectorError(f"{path}: class names file is empty or has blank lines")
    return names


def load_class_names(model_path: Path, metadata: dict[str, str]) -> tuple[list[str], str]:
    """Class names and where they came from: model metadata, else a names file beside it, else COCO-80."""
    for key in ("names", "classes", "class_names"):
        if key in metadata:
            names = _parse_names(metadata[key])
            if names:
                return names, f"model metadata '{key}'"
            raise DetectorError(f"{model_path}: metadata '{key}' holds no readable class names")
    for pattern in NAMES_FILES:
        candidate = model_path.with_name(pattern.format(stem=model_path.stem))
        if candidate.is_file():
            return _read_names_file(candidate), str(candidate)
    return list(COCO80), "built-in COCO-80"
