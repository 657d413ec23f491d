"""A YOLO-family ONNX detector through onnxruntime: image in, ``Detection`` values out (SPEC 3.2).

Everything that can go wrong with a model file (missing, corrupt, an output layout we cannot decode, class
names that do not match the output) fails here, at load, as a ``DetectorError`` naming the path: the frame
callback that later calls ``detect`` never meets a surprise. Letterbox, decode and NMS are numpy; the output
layouts live in ``perception.decoders``. Its settings are ``DetectorParams``, the config's ``detector``
section (``deepspatial.model_store.open_detector`` finds the model file and opens it with them).
"""
from __future__ import annotations

import ast
import functools
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Literal, Mapping, Optional, Sequence

import numpy as np
from pydantic import Field, ValidationError

from perception.decoders import DECODERS, Decoder, Preprocess, infer_layout
from perception.params import Params, explain
from perception.types import Box, Detection

log = logging.getLogger(__name__)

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

#: What ``providers=["auto"]`` expands to, fastest first (only those onnxruntime reports available).
AUTO_PROVIDERS: tuple[str, ...] = ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider")

MAX_CANDIDATES = 3000  # boxes entering NMS, best first
MAX_DETECTIONS = 300


class DetectorError(RuntimeError):
    """The model cannot be used; the message names the file and the reason."""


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


class _Workspace:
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


def resize_bilinear_chw(src: np.ndarray, out: np.ndarray, work: Optional[_Workspace] = None) -> None:
    """Bilinear resize of a planar C x H x W uint8 image into the float32 view ``out`` (C x out_h x out_w)."""
    work = work or _Workspace()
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


def halve_chw(src: np.ndarray, out: np.ndarray, work: _Workspace) -> None:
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
                   flip_channels: bool = False, work: Optional[_Workspace] = None) -> "Letterbox":
    """Scale ``image`` (HxWx3 uint8) to fit the network input ``blob`` (1x3xHxW float32, written in place)
    keeping its aspect; pad the rest with ``pre.pad_value``; multiply by ``pre.scale``.

    YOLOX pads bottom/right (image in the top-left corner, size int(w*r) as its reference code does);
    ultralytics centres the image (size round(w*r), padding split as its LetterBox does).
    """
    work = work or _Workspace()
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


def nms(boxes_xyxy: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression: indices kept, best score first (IoU > threshold is suppressed)."""
    x1, y1, x2, y2 = boxes_xyxy.T
    areas = np.maximum(x2 - x1, 0.0) * np.maximum(y2 - y1, 0.0)
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size:
        i = order[0]
        keep.append(int(i))
        rest = order[1:]
        iw = np.maximum(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0.0)
        ih = np.maximum(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0.0)
        inter = iw * ih
        iou = inter / np.maximum(areas[i] + areas[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.intp)


def batched_nms(boxes_xyxy: np.ndarray, scores: np.ndarray, class_ids: np.ndarray,
                iou_threshold: float) -> np.ndarray:
    """Per-class NMS in one pass: each class is shifted to its own region so classes never suppress each other."""
    if boxes_xyxy.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    span = float(np.max(np.abs(boxes_xyxy))) * 2.0 + 1.0
    shifted = boxes_xyxy + (class_ids.astype(np.float64) * span)[:, None]
    return nms(shifted, scores, iou_threshold)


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


def onnxruntime():
    """The ONNX runtime module (onnxruntime or onnxruntime-gpu: both are ``onnxruntime``), or a DetectorError."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise DetectorError("no ONNX runtime installed: pip install 'deepspatial[cpu]' "
                            "(or 'deepspatial[gpu]' for onnxruntime-gpu on CUDA / Jetson)") from None
    return ort


def select_providers(requested: Sequence[str]) -> list[str]:
    """The requested execution providers that this onnxruntime has, in order; CPU always last as fallback."""
    ort = onnxruntime()

    available = ort.get_available_providers()
    known = set(ort.get_all_providers())
    chosen: list[str] = []
    for name in requested:
        expanded = AUTO_PROVIDERS if name == "auto" else (name,)
        for p in expanded:
            if p not in known:
                raise DetectorError(f"unknown execution provider {p!r}; onnxruntime knows {sorted(known)}")
            if p not in available:
                if name != "auto":
                    log.warning("execution provider %s is not available here; skipped", p)
                continue
            if p not in chosen:
                chosen.append(p)
    if "CPUExecutionProvider" not in chosen:
        chosen.append("CPUExecutionProvider")
    return chosen


def redeclare_input(path: Path, input_hw: tuple[int, int]) -> bytes:
    """The model at ``path`` with its image input declared ``input_hw`` (serialized, for onnxruntime).

    A YOLO export fixes its input size, but the network is convolutional (the grid comes from the input),
    so it can run smaller for speed or larger for small objects; a graph that hard-codes the size fails
    the load-time run at the new size instead. Stored shapes of inner tensors are dropped: they held the
    exported size.
    """
    try:
        import onnx
    except ImportError:
        raise DetectorError(f"{path}: running a fixed-input model at another input_size needs the onnx "
                            "package (pip install onnx), or set detector.input_size to its exported size") from None
    try:
        model = onnx.load(str(path))
    except Exception as err:
        raise DetectorError(f"{path}: not a loadable ONNX model ({type(err).__name__}: {err})") from None
    dims = model.graph.input[0].type.tensor_type.shape.dim
    dims[2].dim_value, dims[3].dim_value = input_hw
    del model.graph.value_info[:]
    for out in model.graph.output:
        for i, d in enumerate(out.type.tensor_type.shape.dim):
            if d.HasField("dim_value") and d.dim_value > 1:
                d.dim_param = f"{out.name}_{i}"
    return model.SerializeToString()


class DetectorParams(Params):
    """The ``detector`` section: which model, how it is read and run. ``model_path`` None: the environment
    variable, then the user cache (``deepspatial.model_store``)."""

    model_path: Optional[str] = None
    layout: Literal[("auto", *DECODERS)] = "auto"  # type: ignore[valid-type]  # auto or a decoder's name
    input_size: int = Field(320, ge=32, le=4096, multiple_of=32)  # 640x480 halves exactly: see README
    # the network input's height / width (the height rounded up to a multiple of 32); 1: square. 0.75 fits a 4:3
    # camera: 640x480 halved is 320x240 in a 320x256 input, where a square one pads 80 rows (README)
    input_aspect: float = Field(0.75, ge=0.25, le=1.0)
    score_threshold: float = Field(0.3, gt=0.0, le=1.0)
    iou_threshold: float = Field(0.45, gt=0.0, le=1.0)
    classes: Optional[list[str]] = None
    intra_op_threads: int = Field(1, ge=1, le=64)  # at 30 Hz 2 threads cost 25 % more CPU for no speed: README
    # frames beyond this rate are coasted, not detected (perception.detection_rate); 0: detect every frame
    max_rate_hz: float = Field(0.0, ge=0.0, le=1000.0)
    providers: list[str] = Field(default_factory=lambda: ["CPUExecutionProvider"])

    @property
    def input_height(self) -> int:
        """The network input's height: ``input_size * input_aspect`` rounded up to the models' stride, 32."""
        return max(32, 32 * math.ceil(self.input_size * self.input_aspect / 32 - 1e-9))


class Detector:
    """One loaded model: ``detect(rgb_image) -> list[Detection]`` in pixels of the image given.

    ``input_size`` is the network input's width, ``input_size * input_aspect`` (up to a multiple of 32) its
    height; a convolutional model exported at a fixed square size is re-declared at that input (a silent
    mismatch would letterbox to the wrong size). ``classes`` keeps only those class names (None = all).
    ``layout`` is 'auto' (chosen from the output shape) or one of ``perception.decoders.DECODERS``.
    ``provider_options`` maps a provider name to its onnxruntime options (e.g. the TensorRT engine cache);
    options of a provider not chosen are ignored. One ``detect`` at a time per instance (the network input
    buffer is reused across frames); give each worker thread its own Detector.
    """

    def __init__(self, model_path: str | Path, params: Optional[DetectorParams] = None, *,
                 provider_options: Optional[Mapping[str, Mapping[str, str]]] = None, **overrides) -> None:
        """``params`` (default: ``DetectorParams()``) with any of its fields overridden by keyword."""
        self.path = Path(model_path)
        try:
            p = DetectorParams(**{**(params.model_dump() if params is not None else {}), **overrides})
        except ValidationError as err:
            raise DetectorError(f"{self.path}: detector {explain(err)}") from None
        self.params = p
        self.score_threshold = p.score_threshold
        self.iou_threshold = p.iou_threshold
        self.providers = select_providers(p.providers)
        self._provider_options = {k: dict(v) for k, v in (provider_options or {}).items()}
        self.exported_hw: Optional[tuple[int, int]] = None  # a fixed input re-declared at input_size
        self._session = self._open_session(p.intra_op_threads)
        inp = self._session.get_inputs()[0]
        self.input_hw = self._input_hw(inp.shape, p.input_size, p.input_height)
        if self.exported_hw is not None:
            self._session = self._open_session(p.intra_op_threads, redeclared_hw=self.input_hw)
            inp = self._session.get_inputs()[0]
        self.input_name = inp.name
        self._input_dtype = np.float16 if inp.type == "tensor(float16)" else np.float32
        metadata = dict(self._session.get_modelmeta().custom_metadata_map)
        self.names, self.names_source = load_class_names(self.path, metadata)
        self.decoder: Decoder = self._choose_decoder(p.layout)
        self.layout = self.decoder.name
        self._class_mask = self._make_class_mask(p.classes)
        self._blob = np.empty((1, 3, *self.input_hw), dtype=np.float32)  # reused: one detect at a time
        self._work = _Workspace()
        #: the last ``detect``'s stages: letterbox (resize + layout), inference, postprocess (decode + NMS)
        self.last_timings_ms: dict[str, float] = {}

    # -- load-time checks -------------------------------------------------------------------------
    def _open_session(self, threads: int, redeclared_hw: Optional[tuple[int, int]] = None):
        """An onnxruntime session; ``redeclared_hw``: the model's fixed input re-declared at that size."""
        ort = onnxruntime()

        if not self.path.is_file():
            raise DetectorError(f"{self.path}: no such model file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        # Idle worker threads must sleep, not spin: on a small CPU spinning steals the gate's core
        # (measured in-process: +2.8 ms added gate latency with 2 spinning threads, +0.5 ms with 1).
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        try:
            chosen = [(p, self._provider_options[p]) if p in self._provider_options else p
                      for p in self.providers]
            model = str(self.path) if redeclared_hw is None else redeclare_input(self.path, redeclared_hw)
            return ort.InferenceSession(model, sess_options=opts, providers=chosen)
        except DetectorError:
            raise
        except Exception as err:  # onnxruntime raises its own pybind types (InvalidProtobuf, Fail, ...)
            raise DetectorError(f"{self.path}: not a loadable ONNX model ({type(err).__name__}: {err})") from None

    def _input_hw(self, shape: Sequence, input_size: int, input_height: int) -> tuple[int, int]:
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise DetectorError(f"{self.path}: expected an image input [1, 3, H, W], got {list(shape)}")
        h, w = shape[2], shape[3]
        if isinstance(h, int) and isinstance(w, int) and h > 0 and w > 0:
            if (input_height, input_size) == (h, w):
                return h, w
            if h != w:
                raise DetectorError(
                    f"{self.path}: the model's input is fixed at {h}x{w} but the configured input is "
                    f"{input_height}x{input_size}; set detector.input_size: {w} and input_aspect: {h / w:g}")
            self.exported_hw = (h, w)  # a square export of a convolutional net: tried at the configured input
        return input_height, input_size

    def _choose_decoder(self, layout: str) -> Decoder:
        """Run the model once on a blank input: proves it executes and gives the real output shape."""
        blank = np.zeros((1, 3, *self.input_hw), dtype=self._input_dtype)
        try:
            out = self._run(blank)
        except Exception as err:
            hint = "" if self.exported_hw is None else \
                f"; it was exported for {self.exported_hw[0]}x{self.exported_hw[1]}: set detector.input_size: " \
                f"{self.exported_hw[0]}, input_aspect: 1"
            raise DetectorError(f"{self.path}: the model fails to run on a {self.input_hw} input "
                                f"({type(err).__name__}: {err}){hint}") from None
        shape = tuple(out.shape)
        try:
            name = layout if layout != "auto" else infer_layout(shape, self.input_hw, len(self.names))
            decoder = DECODERS[name](self.input_hw)
            num_classes = decoder.num_classes(shape)
        except ValueError as err:
            if self.exported_hw is not None:
                err = (f"exported for {self.exported_hw[0]}x{self.exported_hw[1]}, it does not run at "
                       f"{self.input_hw[0]}x{self.input_hw[1]} ({err}); set detector.input_size: {self.exported_hw[0]}, "
                       "input_aspect: 1")
            raise DetectorError(f"{self.path}: {err}") from None
        if num_classes != len(self.names):
            raise DetectorError(
                f"{self.path}: the {name} output {list(shape)} holds {num_classes} classes but "
                f"{self.names_source} gives {len(self.names)} names; put a names file "
                f"'{self.path.stem}.names' (one class a line) beside the model")
        return decoder

    def _make_class_mask(self, classes: Optional[Iterable[str]]) -> Optional[np.ndarray]:
        if classes is None:
            return None
        wanted = list(classes)
        unknown = [c for c in wanted if c not in self.names]
        if unknown:
            raise DetectorError(f"{self.path}: class filter names {unknown} that the model does not have")
        return np.isin(np.asarray(self.names), wanted)

    def _run(self, blob: np.ndarray) -> np.ndarray:
        out = np.asarray(self._session.run(None, {self.input_name: blob})[0], dtype=np.float32)
        return out[None] if out.ndim == 2 else out

    # -- per frame --------------------------------------------------------------------------------
    def detect(self, image: np.ndarray, *, bgr: bool = False) -> list[Detection]:
        """Detections in ``image`` (HxWx3 uint8, RGB unless ``bgr``), best score first.

        Raises ValueError for an image of the wrong shape or type (the caller drops that frame).
        """
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
            raise ValueError(f"detect: expected an HxWx3 uint8 image, got {got}")
        if image.shape[0] < 1 or image.shape[1] < 1:
            raise ValueError(f"detect: empty image {image.shape}")
        t0 = time.perf_counter()
        lb = letterbox_into(image, self._blob, self.decoder.preprocess,
                            flip_channels=self.decoder.preprocess.bgr != bgr, work=self._work)
        blob = self._blob if self._input_dtype == np.float32 else self._blob.astype(self._input_dtype)
        t1 = time.perf_counter()
        out = self._run(blob)
        t2 = time.perf_counter()
        detections = self.postprocess(out, lb)
        self.last_timings_ms = {"letterbox": (t1 - t0) * 1e3, "inference": (t2 - t1) * 1e3,
                                "postprocess": (time.perf_counter() - t2) * 1e3}
        return detections

    def postprocess(self, output: np.ndarray, lb: Letterbox) -> list[Detection]:
        """Raw output -> thresholded, class-filtered, per-class-NMS'd detections in image pixels."""
        with np.errstate(over="ignore", invalid="ignore"):  # garbage in: filtered below, not warned per frame
            boxes, class_scores = self.decoder.decode(output, self.score_threshold)
        if self._class_mask is not None:
            class_scores = np.where(self._class_mask[None, :], class_scores, 0.0)
        class_ids = np.argmax(class_scores, axis=1)
        scores = class_scores[np.arange(class_scores.shape[0]), class_ids]
        # a broken model's NaN/inf score or box (obj * class overflowing) is no detection at all
        usable = np.isfinite(scores) & np.isfinite(boxes).all(axis=1)
        keep = np.flatnonzero(usable & (scores >= self.score_threshold))
        if keep.size > MAX_CANDIDATES:
            keep = keep[np.argsort(-scores[keep], kind="stable")[:MAX_CANDIDATES]]
        boxes, scores, class_ids = boxes[keep].astype(np.float64), scores[keep], class_ids[keep]
        kept = batched_nms(boxes, scores, class_ids, self.iou_threshold)[:MAX_DETECTIONS]
        image_boxes = lb.to_image(boxes[kept])
        detections = []
        for (x1, y1, x2, y2), s, c in zip(image_boxes, scores[kept], class_ids[kept]):
            if x2 - x1 <= 0.0 or y2 - y1 <= 0.0:
                continue
            detections.append(Detection(Box.from_corners(float(x1), float(y1), float(x2), float(y2)),
                                        self.names[int(c)], float(s)))
        return detections

    def __repr__(self) -> str:
        return (f"Detector({str(self.path)!r}, layout={self.layout}, input={self.input_hw}, "
                f"classes={len(self.names)}, providers={self.providers})")
