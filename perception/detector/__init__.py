"""The YOLO-family ONNX detector, one noun a file: ``detector`` (the Detector), ``params`` (its config
section), ``letterbox`` (image -> network input), ``nms``, ``class_names``, ``session`` (onnxruntime,
providers, input re-declaration) and ``errors``. Its names are handed on here."""
from perception.detector.class_names import COCO80, NAMES_FILES, load_class_names
from perception.detector.detector import MAX_CANDIDATES, MAX_DETECTIONS, Detector
from perception.detector.errors import DetectorError
from perception.detector.letterbox import (Letterbox, Workspace, halve_chw, letterbox, letterbox_into,
                                          resize_bilinear_chw)
from perception.detector.nms import batched_nms, nms
from perception.detector.params import DetectorParams
from perception.detector.session import AUTO_PROVIDERS, onnxruntime, open_session, redeclare_input, select_providers

__all__ = [
    "AUTO_PROVIDERS", "COCO80", "MAX_CANDIDATES", "MAX_DETECTIONS", "NAMES_FILES", "Detector", "DetectorError",
    "DetectorParams", "Letterbox", "Workspace", "batched_nms", "halve_chw", "letterbox", "letterbox_into",
    "load_class_names", "nms", "onnxruntime", "open_session", "redeclare_input", "resize_bilinear_chw",
    "select_providers",
]
