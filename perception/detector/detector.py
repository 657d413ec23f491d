"""A YOLO-family ONNX detector through onnxruntime: image in, ``Detection`` values out (SPEC 3.2).

Everything that can go wrong with a model file (missing, corrupt, an output layout we cannot decode, class
names that do not match the output) fails here, at load, as a ``DetectorError`` naming the path: the frame
callback that later calls ``detect`` never meets a surprise. Letterbox, decode and NMS are numpy; the output
layouts live in ``perception.decoders``. Its settings are ``DetectorParams``, the config's ``detector``
section (``deepspatial.model_store.open_detector`` finds the model file and opens it with them).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence

import numpy as np
from pydantic import ValidationError

from perception.decoders import DECODERS, Decoder, infer_layout
from perception.detector.class_names import load_class_names
from perception.detector.errors import DetectorError
from perception.detector.letterbox import Letterbox, Workspace, letterbox_into
from perception.detector.nms import batched_nms
from perception.detector.params import DetectorParams
from perception.detector.session import open_session, select_providers
from perception.params import explain
from perception.types import Box, Detection

MAX_CANDIDATES = 3000  # boxes entering NMS, best first
MAX_DETECTIONS = 300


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
        self._work = Workspace()
        #: the last ``detect``'s stages: letterbox (resize + layout), inference, postprocess (decode + NMS)
        self.last_timings_ms: dict[str, float] = {}

    # -- load-time checks -------------------------------------------------------------------------
    def _open_session(self, threads: int, redeclared_hw: Optional[tuple[int, int]] = None):
        """An onnxruntime session; ``redeclared_hw``: the model's fixed input re-declared at that size."""
        return open_session(self.path, self.providers, self._provider_options, threads, redeclared_hw)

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
